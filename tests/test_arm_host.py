"""The robot's Arm CPU (#37): hostinfo reads Arm features from ``getauxval(AT_HWCAP/AT_HWCAP2)`` as a
board is read (qemu-user emulates the auxiliary vector, not /proc/cpuinfo), names the model by
``CPU part``, never an x86 name on aarch64; a run under an emulator is detected, recorded in the host
block and every latency of it labelled ``emulated (qemu-user): not a latency``: flagged in the
console table, never ranked by the report, never judged by check. Runs on any host: the auxv
reader, the machine name and /proc/cpuinfo are fed, never read from the machine the tests run on."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from drift_edge import catalog, hostinfo
from drift_edge.bench.schema import validate_results
from drift_edge.check import NO_BUDGET, evaluate, exit_code
from drift_edge.check.verdicts import PASS, unjudged_latency
from drift_edge.profiles import parse_profile

#: the bits of arch/arm64/include/uapi/asm/hwcap.h (checked against the Linux header)
FP, ASIMD, AES, PMULL, SHA1, SHA2, CRC32, ATOMICS = (1 << 0, 1 << 1, 1 << 3, 1 << 4, 1 << 5, 1 << 6, 1 << 7,
                                                     1 << 8)
FPHP, ASIMDHP, CPUID, ASIMDRDM, LRCPC, DCPOP = 1 << 9, 1 << 10, 1 << 11, 1 << 12, 1 << 15, 1 << 16
ASIMDDP, SVE = 1 << 20, 1 << 22
I8MM2, SVE2_2 = 1 << 13, 1 << 1
#: what qemu's -cpu cortex-a76 (and a Pi 5) presents: no SVE, no HWCAP2
A76 = (FP | ASIMD | AES | PMULL | SHA1 | SHA2 | CRC32 | ATOMICS | FPHP | ASIMDHP | CPUID | ASIMDRDM | LRCPC | DCPOP
       | ASIMDDP, 0)
NEOVERSE_V1 = (A76[0] | SVE, I8MM2)
A72 = (FP | ASIMD | AES | PMULL | SHA1 | SHA2 | CRC32 | CPUID, 0)

A76_CPUINFO = "".join(f"""processor\t: {i}
BogoMIPS\t: 108.00
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp
CPU implementer\t: 0x41
CPU architecture: 8
CPU variant\t: 0x4
CPU part\t: 0xd0b
CPU revision\t: 1

""" for i in range(4))
#: what qemu 7.2 shows an aarch64 guest: the x86 host's own file
X86_CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 106
model name\t: Intel(R) Xeon(R) Processor @ 2.60GHz
flags\t\t: fpu vme de pse tsc msr pae mce cx8 sse sse2 avx avx2 avx512f avx512_vnni

"""


@pytest.fixture
def board(monkeypatch):
    """Make hostinfo read a machine of ``machine``, with AT_HWCAP/AT_HWCAP2 ``caps`` and the
    /proc/cpuinfo ``text``; the cached read is cleared before and after."""
    def read(machine: str, caps, text: str):
        monkeypatch.setattr(hostinfo.platform, "machine", lambda: machine)
        monkeypatch.setattr(hostinfo, "read_hwcaps", lambda: caps)
        monkeypatch.setattr(hostinfo, "_read_cpuinfo", lambda: text)
        # tests/conftest.py may cap isa_flags at AVX2 (the isa-cap re-run): read the fed board here
        monkeypatch.setattr(hostinfo, "isa_flags", lambda: {f: f in hostinfo._cpuinfo()[1] for f in hostinfo.ISA_FLAGS})
        hostinfo._cpuinfo.cache_clear()
        return hostinfo
    yield read
    hostinfo._cpuinfo.cache_clear()


def test_the_hwcap_bits_are_the_linux_arm64_ones():
    assert hostinfo.AT_HWCAP == 16 and hostinfo.AT_HWCAP2 == 26
    assert hostinfo.ARM_HWCAP == {"asimd": 1 << 1, "asimddp": 1 << 20, "sve": 1 << 22}
    assert hostinfo.ARM_HWCAP2 == {"sve2": 1 << 1, "i8mm": 1 << 13}
    assert hostinfo.hwcap_flags(*A76) == {"asimd", "asimddp"}
    assert hostinfo.hwcap_flags(*NEOVERSE_V1) == {"asimd", "asimddp", "sve", "i8mm"}
    assert hostinfo.hwcap_flags(SVE | ASIMD, SVE2_2) == {"asimd", "sve", "sve2"}


def test_the_auxv_reader_reads_this_process():
    caps = hostinfo.read_hwcaps()          # x86 too: getauxval answers (AT_HWCAP is x86's CPUID word there)
    assert caps is None or (isinstance(caps[0], int) and isinstance(caps[1], int))


@pytest.mark.parametrize("caps, cls", [(A76, "neon_dotprod"), (NEOVERSE_V1, "sve"), ((A76[0] | SVE, 0), "sve"),
                                       (A72, "neon"), ((ASIMD, 0), "neon")])
def test_an_arm_board_is_classed_by_its_hwcaps_without_any_cpuinfo(board, caps, cls):
    h = board("aarch64", caps, "")
    assert h.host_class() == cls
    assert h.isa_flags()["asimd"] and h.isa_flags()["sve"] == (cls == "sve")
    assert h.cpu_model() == hostinfo.UNKNOWN_ARM


def test_a_cortex_a76_read_as_a_board_is_neon_dotprod_and_named_by_its_cpu_part(board):
    h = board("aarch64", A76, A76_CPUINFO)
    assert h.host_class() == "neon_dotprod" and h.cpu_model() == "ARM Cortex-A76"
    info = h.host_info()
    assert info["host_class"] == "neon_dotprod" and info["cpu_model"] == "ARM Cortex-A76"
    assert info["isa"]["asimddp"] and not info["isa"]["sve"] and not info["isa"]["avx2"]


def test_the_hwcaps_decide_over_a_cpuinfo_that_says_otherwise(board):
    h = board("aarch64", NEOVERSE_V1, A76_CPUINFO)    # a fake cpuinfo bound over /proc: the auxv is the CPU
    assert h.host_class() == "sve"


def test_under_qemu_user_the_x86_cpuinfo_is_never_taken(board):
    """qemu 7.2: an aarch64 guest reads the x86 host's /proc/cpuinfo; the class is the hwcap's,
    no x86 flag or model name appears."""
    h = board("aarch64", A76, X86_CPUINFO)
    assert h.host_class() == "neon_dotprod"
    assert h.cpu_model() == hostinfo.UNKNOWN_ARM and "Xeon" not in h.cpu_model()
    assert not any(h.isa_flags()[f] for f in ("avx2", "avx512f", "avx512_vnni"))


def test_without_hwcaps_an_arm_cpuinfo_still_gives_its_features(board):
    assert board("aarch64", None, A76_CPUINFO).host_class() == "neon_dotprod"
    assert board("aarch64", None, X86_CPUINFO).host_class() == "neon"      # every AArch64 core has ASIMD
    assert hostinfo.cpu_model() == hostinfo.UNKNOWN_ARM


def test_arm_models_by_cpu_part():
    def text(*parts, impl="0x41"):
        return "".join(f"processor\t: {i}\nCPU implementer\t: {impl}\nCPU part\t: {p}\n\n" for i, p in enumerate(parts))
    assert hostinfo.arm_model(text("0xd41")) == "ARM Cortex-A78"
    assert hostinfo.arm_model(text("0xd40")) == "ARM Neoverse V1"
    assert hostinfo.arm_model(text("0xd4f")) == "ARM Neoverse V2"
    assert hostinfo.arm_model(text("0xd0c")) == "ARM Neoverse N1"
    assert hostinfo.arm_model(text("0xd08", "0xd08")) == "ARM Cortex-A72"
    assert hostinfo.arm_model(text("0xd05", "0xd05", "0xd0b")) == "ARM Cortex-A55 + ARM Cortex-A76"
    assert hostinfo.arm_model(text("0x004", impl="0x4e")) == "NVIDIA part 0x004"
    assert hostinfo.arm_model(X86_CPUINFO) == hostinfo.UNKNOWN_ARM
    assert hostinfo.arm_model("") == hostinfo.UNKNOWN_ARM


def test_an_x86_host_is_read_as_before(board):
    h = board("x86_64", None, X86_CPUINFO)
    assert h.cpu_model() == "Intel(R) Xeon(R) Processor @ 2.60GHz" and h.host_class() == "avx512_vnni"


# ---------------------------------------------------------------- emulation

X86_MODALIAS = "cpu:type:x86,ven0000fam0006mod006A:feature:,0000,0001\n"
ARM_MODALIAS = "cpu:type:aarch64:feature:,0000,0001,0002\n"


@pytest.mark.parametrize("cpuinfo, modalias, release", [
    (X86_CPUINFO, "", "6.1.0"),                      # qemu 7.2's own /proc/cpuinfo
    (A76_CPUINFO, X86_MODALIAS, "6.1.0"),            # a fake A76 cpuinfo bound over it: sysfs is the host's
    (A76_CPUINFO, "", "6.1.0-28-cloud-amd64"),       # no sysfs: the kernel's name
])
def test_qemu_user_is_detected(cpuinfo, modalias, release):
    e = hostinfo.emulation("aarch64", cpuinfo, modalias, release, env={})
    assert e["emulated"] and e["emulator"] == "qemu-user" and len(e["evidence"]) == 1


def test_a_real_board_and_a_real_x86_are_not_emulated():
    assert hostinfo.emulation("aarch64", A76_CPUINFO, ARM_MODALIAS, "6.6.51+rpt-rpi-2712", env={}) == \
        {"emulated": False, "emulator": None, "evidence": []}
    assert not hostinfo.emulation("x86_64", X86_CPUINFO, X86_MODALIAS, "6.1.0-28-cloud-amd64", env={})["emulated"]


def test_the_lane_says_so_explicitly_and_can_override():
    e = hostinfo.emulation("aarch64", A76_CPUINFO, ARM_MODALIAS, "6.6", env={"DRIFT_EDGE_EMULATED": "1"})
    assert e["emulated"] and e["emulator"] == "qemu-user" and e["evidence"] == ["DRIFT_EDGE_EMULATED=1"]
    e = hostinfo.emulation("aarch64", A76_CPUINFO, ARM_MODALIAS, "6.6",
                           env={"DRIFT_EDGE_EMULATED": "1", "DRIFT_EDGE_EMULATOR": "box64"})
    assert e["emulator"] == "box64"
    assert not hostinfo.emulation("aarch64", X86_CPUINFO, X86_MODALIAS, "6.1-amd64",
                                  env={"DRIFT_EDGE_EMULATED": "0"})["emulated"]


def test_the_host_record_says_it_was_emulated(board, monkeypatch):
    h = board("aarch64", A76, X86_CPUINFO)
    monkeypatch.setattr(hostinfo, "emulation", lambda: {"emulated": True, "emulator": "qemu-user",
                                                        "evidence": ["test"]})
    info = h.host_info()
    assert info["emulated"] is True and info["emulator"] == "qemu-user" and info["emulation_evidence"] == ["test"]
    assert info["machine"] == "aarch64" and info["host_class"] == "neon_dotprod"
    assert "Xeon" not in info["cpu_model"]


def test_this_machine_records_whether_it_is_emulated():
    assert isinstance(hostinfo.host_info()["emulated"], bool)


# ---------------------------------------------------------------- what consumers do with it

NOTE = "emulated (qemu-user): not a latency"
EMU_HOST = {"cpu_model": "ARM Cortex-A76", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
            "machine": "aarch64", "isa": {f: f in ("asimd", "asimddp") for f in hostinfo.ISA_FLAGS},
            "host_class": "neon_dotprod", "versions": {"python": "3.11"}, "loadavg_before": [0.1],
            "loadavg_after": [0.1], "gemm_gflops": {"1": 2.0},
            "emulated": True, "emulator": "qemu-user", "emulation_evidence": ["DRIFT_EDGE_EMULATED=1"]}


def test_every_runtime_on_an_emulated_host_carries_the_note():
    assert catalog.emulation_note(EMU_HOST) == NOTE and catalog.is_emulated_note(NOTE)
    for rt in ("onnxruntime", "executorch", "torch", "torchscript"):
        assert catalog.host_latency_note(rt, EMU_HOST) == NOTE
    real = {**EMU_HOST, "emulated": False}
    assert catalog.host_latency_note("onnxruntime", real) is None
    assert catalog.host_latency_note("executorch", real) is None                 # on its target
    assert catalog.host_latency_note("executorch", {"machine": "x86_64"}) == catalog.latency_note("executorch",
                                                                                                 "x86_64")
    assert not catalog.is_emulated_note(catalog.latency_note("executorch", "x86_64"))


def _rec(runtime, precision, ms, note=True):
    r = {"arch": "drift", "preset": "edge", "runtime": runtime, "precision": precision, "threads": 1, "batch": 1,
         "p50_ms": ms, "p90_ms": ms * 1.1, "round_p50_ms": [ms], "round_p90_ms": [ms * 1.1], "status": "ok",
         "noisy": False, "weights": "trained"}
    if note:
        r["latency_note"] = NOTE
    return r


def _doc(note=True):
    return {"schema_version": 1, "host": copy.deepcopy(EMU_HOST), "settings": {},
            "results": [_rec("onnxruntime", "fp32", 100.0, note), _rec("onnxruntime", "int8-static", 30.0, note)]}


PROFILE = {"preset": "edge", "threads": [1], "archs": ["drift"],
           "variants": ["onnxruntime:fp32", "onnxruntime:int8-static"],
           "budgets": [{"kind": "absolute", "name": "int8", "variant": "onnxruntime:int8-static", "p50_ms": 40.0},
                       {"kind": "relative", "name": "int8-vs-fp32", "variant": "onnxruntime:int8-static",
                        "reference": "onnxruntime:fp32", "max_ratio": 0.5}]}


def test_the_results_schema_accepts_the_host_fields_and_checks_their_types():
    assert validate_results(_doc(), complete=False) == []
    bad = _doc()
    bad["host"].update(emulated="yes", emulator=3, emulation_evidence="x")
    errs = validate_results(bad, complete=False)
    assert any("emulated" in e for e in errs) and any("emulator" in e for e in errs)
    assert any("emulation_evidence" in e for e in errs)


def test_the_bench_table_flags_an_emulated_latency_and_says_why():
    from drift_edge.console import bench_table, host_label
    lines = bench_table(_doc()).splitlines()
    rows = [ln for ln in lines if " onnxruntime " in ln]
    assert rows and all(ln.rstrip().endswith("EMULATED") and "OFF-TARGET" not in ln for ln in rows)
    assert [ln for ln in lines if ln.startswith(f"EMULATED: {NOTE}")]
    assert host_label(EMU_HOST) == "ARM Cortex-A76 (neon_dotprod, 2 cores, emulated by qemu-user)"
    assert "EMULATED" not in bench_table({**_doc(), "results": [_rec("onnxruntime", "fp32", 1.0, note=False)]})


@pytest.mark.parametrize("note", [True, False])   # False: the records were written without the label
def test_check_never_judges_an_emulated_latency(note):
    from drift_edge.catalog import label_emulated
    doc = _doc(note)
    profile = parse_profile(PROFILE, "arm.toml")
    # the same numbers on the real board pass
    real = copy.deepcopy(doc)
    real["host"]["emulated"] = False
    for r in real["results"]:
        r.pop("latency_note", None)
    assert {v.verdict for v in evaluate(profile, real)} == {PASS}
    label_emulated(doc)                # what `drift-edge check --results` does to a file it reads
    assert all(r["latency_note"] == NOTE for r in doc["results"])
    verdicts = evaluate(profile, doc)
    assert verdicts and all(v.verdict == NO_BUDGET for v in verdicts)
    assert all(NOTE in v.note for v in verdicts)
    why = unjudged_latency(profile, doc, verdicts)
    assert why and why.startswith("nothing judged") and exit_code(verdicts, why) == 1
    allowed = parse_profile({**PROFILE, "allow_unjudged_latency": True}, "arm.toml")
    assert unjudged_latency(allowed, doc, evaluate(allowed, doc)) is None


RECORDED = Path(__file__).parent / "data" / "hosts" / "amd-epyc-avx2" / "check-ci-tiny.json"


@pytest.mark.parametrize("emulated", [True, False])
def test_check_results_cli_gives_no_budget_and_exits_1_on_an_emulated_host(emulated, tmp_path, capsys):
    """A recorded check's results relabelled as a Cortex-A76 measured under qemu-user, with no
    latency note on its records: `check --results` judges nothing (NO_BUDGET, the note) and exits 1
    'nothing judged'; the same file from the real board passes."""
    from cli_run import run
    doc = json.loads(RECORDED.read_text())
    for k in ("verdicts", "check_exit_code", "profile"):
        doc.pop(k, None)
    doc["host"].update({k: v for k, v in EMU_HOST.items() if k in ("cpu_model", "machine", "isa", "host_class")},
                       emulated=emulated, **({"emulator": "qemu-user"} if emulated else {}))
    for r in doc["results"]:
        r.pop("latency_note", None)
    p = tmp_path / "results.json"
    p.write_text(json.dumps(doc))
    prof = tmp_path / "arm.toml"
    prof.write_text('preset = "tiny"\nthreads = [2]\narchs = ["drift"]\n'
                    'variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]\n'
                    '[[budgets]]\nkind = "absolute"\nname = "int8"\nvariant = "onnxruntime:int8-static"\n'
                    'p50_ms = 10.0\n')
    rc = run("check", "--profile", prof, "--results", p, "--exports", tmp_path / "none", "--reports",
             tmp_path / "reports", "--json", tmp_path / "check.json")
    out = capsys.readouterr()
    text = out.out + out.err
    if not emulated:
        assert rc == 0, text
        return
    assert rc == 1, text
    assert "FAILED: nothing judged" in text, text
    got = json.loads((tmp_path / "check.json").read_text())
    assert [v["verdict"] for v in got["verdicts"] if v["kind"] == "absolute"] == [NO_BUDGET]
    assert all(NOTE in v["note"] for v in got["verdicts"])
    assert all(r["latency_note"] == NOTE for r in got["results"])


def test_the_report_never_ranks_nor_recommends_an_emulated_latency():
    from drift_edge.report.recommendations import candidates_for
    from drift_edge.report.constraints import Constraint
    from drift_edge.report.tables import ranking_tables
    from drift_edge.report.variants import collect_variants
    results = [{**_rec("onnxruntime", p, ms, note), "host": h, "preset": "tiny"}
               for h, note in (("emu", False), ("pi5", False)) for p, ms in (("fp32", 3.0), ("int8-static", 1.0))]
    merged = {"hosts": {"emu": copy.deepcopy(EMU_HOST), "pi5": {**EMU_HOST, "emulated": False}}, "results": results}
    vs = collect_variants(merged, {})
    emu = [v for v in vs if v.host == "emu"]
    assert emu and all(v.latency_note == NOTE and NOTE in v.label for v in emu)
    assert all(v.latency_note is None for v in vs if v.host == "pi5")
    c = Constraint(profile="p", latency_budget_ms=10.0)
    assert candidates_for(vs, "emu", c) == []
    assert len(candidates_for(vs, "pi5", c)) == 2
    ranks = [row[0] for t in ranking_tables(vs) if t.title.endswith(" on emu") for row in t.rows]
    assert ranks and set(ranks) == {"—"}


def test_a_bench_run_the_lane_marks_emulated_labels_every_record(tmp_path, monkeypatch, capsys):
    """A real (tiny, quick) bench with ``DRIFT_EDGE_EMULATED=1``, as the emulated Arm lane runs it:
    the host record says so, every record carries the note, the console table flags it."""
    from cli_run import run
    from drift_edge.export import export_arch
    export_arch("raw-only", "tiny", tmp_path / "exports", random_init=True, formats=("onnx",), quantize="none",
                progress=False)
    monkeypatch.setenv("DRIFT_EDGE_EMULATED", "1")
    out = tmp_path / "bench.json"
    rc = run("bench", "--exports", tmp_path / "exports", "--preset", "tiny", "--arch", "raw-only", "--runtime",
             "onnxruntime", "--precision", "fp32", "--threads", "1", "--quick", "--json", out,
             "--reports", tmp_path / "reports", "--no-progress")
    cap = capsys.readouterr()
    text = cap.out
    assert rc == 0, cap.out + cap.err
    doc = json.loads(out.read_text())
    assert validate_results(doc) == []
    assert doc["host"]["emulated"] is True and doc["host"]["emulator"] == "qemu-user"
    assert doc["results"] and all(r["latency_note"] == NOTE for r in doc["results"])
    assert "EMULATED" in text and f"EMULATED: {NOTE}" in text
