"""Host classes: classification from ISA flags, budgets per class, peaks that are peaks. Runs on
any host: fed the recorded AVX2 results (tests/data/hosts) and records made up for the other
classes, never the machine the tests run on."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from drift_edge.bench.peaks import hold_peaks
from drift_edge.bench.schema import BenchRecord
from drift_edge.check import NO_BUDGET, evaluate, exit_code, host_class_notes
from drift_edge.errors import BadInput
from drift_edge.hostinfo import HOST_CLASSES, OTHER, classify, host_class_of, int8_saturates
from drift_edge.profiles import load_profile, parse_profile

DATA = Path(__file__).parent / "data" / "hosts"
AVX2_STUDY = DATA / "amd-epyc-avx2" / "run-latency-study-edge-drift.json"
NO = dict.fromkeys(("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16",
                    "asimd", "asimddp", "sve", "i8mm"), False)
#: flags of one CPU of each class (as /proc/cpuinfo reports them)
FLAGS = {
    "amx": {**NO, "avx2": True, "avx512f": True, "avx512_vnni": True, "avx512_bf16": True, "amx_tile": True,
            "amx_int8": True, "amx_bf16": True},                                        # Sapphire Rapids
    "avx512_vnni": {**NO, "avx2": True, "avx512f": True, "avx512_vnni": True},          # Cascade Lake, Zen 4
    "avx_vnni": {**NO, "avx2": True, "avx_vnni": True},                                 # Alder Lake
    "avx512": {**NO, "avx2": True, "avx512f": True},                                    # Skylake-SP
    "avx2": {**NO, "avx2": True},                                                       # Zen 3, the EPYC here
    "sve": {**NO, "asimd": True, "asimddp": True, "sve": True, "i8mm": True},            # Neoverse V1 (Graviton3)
    "neon_dotprod": {**NO, "asimd": True, "asimddp": True},                             # Cortex-A76
    "neon": {**NO, "asimd": True},                                                      # Cortex-A72
}


def study(cls: str | None = None) -> dict:
    """The recorded AVX2 edge DRIFT study, or the same numbers relabelled as another class."""
    doc = json.loads(AVX2_STUDY.read_text())
    if cls is not None:
        doc["host"]["isa"] = dict(FLAGS[cls])
        doc["host"]["machine"] = "aarch64" if cls in ("neon", "neon_dotprod", "sve") else "x86_64"
    return doc


def with_ratio(doc: dict, arch: str, variant: str, reference: str, ratio: float, threads: int = 2) -> dict:
    """``doc`` with ``variant``'s latency set to ``ratio`` x ``reference``'s (same arch and threads)."""
    doc = copy.deepcopy(doc)
    idx = {(r["arch"], r["runtime"], r["precision"], r["threads"]): r for r in doc["results"]}
    ref = idx[(arch, *reference.split(":"), threads)]
    rec = idx[(arch, *variant.split(":"), threads)]
    rec["round_p50_ms"] = [x * ratio for x in ref["round_p50_ms"]]
    rec["p50_ms"] = ref["p50_ms"] * ratio
    return doc


def slowed(doc: dict, arch: str, variant: str, factor: float, threads: int = 2) -> dict:
    doc = copy.deepcopy(doc)
    for r in doc["results"]:
        if (r["arch"], f"{r['runtime']}:{r['precision']}", r["threads"]) == (arch, variant, threads):
            r["round_p50_ms"] = [x * factor for x in r["round_p50_ms"]]
            r["p50_ms"] *= factor
    return doc


def verdict(verdicts, budget, arch="drift", threads=2):
    return next(v for v in verdicts if v.budget == budget and v.arch == arch and v.threads == threads)


# --------------------------------------------------------------------------- classification
@pytest.mark.parametrize("cls", list(FLAGS))
def test_each_class_is_recognised_from_its_flags(cls):
    assert classify(FLAGS[cls], "aarch64" if cls.startswith("neon") else "x86_64") == cls


def test_unknown_or_old_cpus_fit_no_class_and_aarch64_always_has_neon():
    assert classify({}, "x86_64") == OTHER and classify(None) == OTHER
    assert classify({"sse4_2": True}, "x86_64") == OTHER
    assert classify({}, "aarch64") == "neon"
    assert set(FLAGS) == set(HOST_CLASSES)


def test_recorded_results_without_a_class_get_it_from_their_flags():
    doc = study()
    assert "host_class" not in doc["host"] and host_class_of(doc["host"]) == "avx2"
    assert host_class_of({**doc["host"], "host_class": "amx"}) == "amx"        # a recorded class wins


def test_u8s8_saturates_only_on_x86_without_vnni():
    assert {c for c in HOST_CLASSES if int8_saturates(c)} == {"avx2", "avx512"}


# --------------------------------------------------------------------------- the shipped ci profile
def test_ci_states_tight_int8_budgets_per_measured_class_and_a_floor_for_every_class():
    p = load_profile("ci")
    by_name: dict[str, set] = {}
    floors = set()
    for b in p.budgets:
        if b.kind == "relative" and b.variants[0][1] == "int8-static":
            if b.host_classes is None:
                floors.add(b.variants[0][0])
            else:
                by_name.setdefault(b.label, set()).update(b.host_classes)
    assert by_name and all({"avx2", "amx", "avx512_vnni"} <= classes for classes in by_name.values())
    assert floors == {"openvino", "onnxruntime"}


def test_ci_judges_the_recorded_avx2_run_by_the_avx2_budget():
    v = evaluate(load_profile("ci"), study())
    ov = verdict(v, "openvino int8/fp32 drift")
    assert ov.host_class == "avx2" and ov.host_classes == ("avx2",) and ov.metric == "best"
    assert ov.budget_value == 0.65 and ov.measured == pytest.approx(17.039682 / 24.428139)


def test_ci_holds_on_avx2_numbers_and_fails_a_1_7x_slowdown_of_drift_fastest_int8():
    """The recorded AVX2 run's records at the best-round ratio of eight `check` runs here (0.511,
    the largest) pass; OpenVINO int8, DRIFT's fastest int8 variant there, made 1.7x slower fails."""
    p = load_profile("ci")
    doc = with_ratio(study(), "drift", "openvino:int8-static", "openvino:fp32", 0.511)
    v = evaluate(p, doc)
    assert verdict(v, "openvino int8/fp32 drift").verdict == "pass"
    v = evaluate(p, slowed(doc, "drift", "openvino:int8-static", 1.7))
    assert verdict(v, "openvino int8/fp32 drift").verdict == "FAIL"


def test_ci_passes_and_fails_on_amx_numbers_by_the_amx_budget():
    """Made up for an AMX host: the median OpenVINO int8/fp32 ratio of ten CI runs there (0.142)."""
    p = load_profile("ci")
    doc = with_ratio(study("amx"), "drift", "openvino:int8-static", "openvino:fp32", 0.142)
    ov = verdict(evaluate(p, doc), "openvino int8/fp32 drift")
    assert ov.verdict == "pass" and ov.host_classes == ("amx",)
    ov = verdict(evaluate(p, slowed(doc, "drift", "openvino:int8-static", 1.7)), "openvino int8/fp32 drift")
    assert ov.verdict == "FAIL"
    # an AVX2 host's ratio is never judged by the AMX budget
    assert verdict(evaluate(p, study()), "openvino int8/fp32 drift").budget_value != 0.185


def test_a_class_without_a_tight_budget_is_measured_and_reported_not_judged_by_it():
    p = load_profile("ci")
    v = evaluate(p, study("avx512"))
    ov = verdict(v, "openvino int8/fp32 drift")
    assert ov.verdict == NO_BUDGET and ov.budget_value is None and ov.measured == pytest.approx(0.6976, 1e-3)
    assert "no budget for host class avx512" in ov.note
    assert verdict(v, "openvino int8/fp32 floor").verdict == "pass"      # the class-free floor judges it
    assert exit_code([x for x in v if x.verdict != "missing"]) == 0      # never a failure
    notes = host_class_notes(p, study("avx512"), v)
    assert notes[0].startswith("host class avx512") and any("openvino int8/fp32 drift" in n for n in notes)


def test_budgets_for_every_class_still_hold_on_every_class():
    p = load_profile("ci")
    for cls in FLAGS:
        v = evaluate(p, study(cls))
        assert verdict(v, "ort fp32/eager").verdict == "pass", cls       # no host_class: every class


# --------------------------------------------------------------------------- profiles naming classes
BASE = {"preset": "edge", "threads": [2], "archs": ["drift"], "variants": ["openvino:fp32", "openvino:int8-static"]}


def _budget(**kw):
    return {"kind": "relative", "name": "ov", "variant": "openvino:int8-static", "reference": "openvino:fp32",
            "max_ratio": 0.5, **kw}


def test_a_profile_naming_an_unknown_host_class_is_refused_in_one_line():
    with pytest.raises(BadInput, match=r"budgets\[0\]\.host_class 'avx3' is not a host class; known: amx"):
        parse_profile({**BASE, "budgets": [_budget(host_class=["avx2", "avx3"])]}, "p.toml")
    with pytest.raises(BadInput, match="host_class"):
        parse_profile({**BASE, "host_class": "sse2", "budgets": [_budget()]}, "p.toml")
    with pytest.raises(BadInput, match="must name at least one"):
        parse_profile({**BASE, "budgets": [_budget(host_class=[])]}, "p.toml")


def test_a_profile_whose_target_class_is_not_the_host_warns():
    p = parse_profile({**BASE, "host_class": "neon_dotprod", "budgets": [_budget()]}, "pi.toml")
    notes = host_class_notes(p, study(), evaluate(p, study()))
    assert any(n.startswith("WARNING") and "targets host class neon_dotprod" in n and "avx2 host" in n for n in notes)
    same = parse_profile({**BASE, "host_class": "avx2", "budgets": [_budget()]}, "x.toml")
    assert not any(n.startswith("WARNING") for n in host_class_notes(same, study(), evaluate(same, study())))


def test_check_cli_unknown_host_class_exit_2(tmp_path, capsys):
    from drift_edge.cli import main
    bad = tmp_path / "bad.toml"
    bad.write_text('preset = "edge"\nthreads = [2]\nvariants = ["openvino:fp32", "openvino:int8-static"]\n'
                   '[[budgets]]\nkind = "relative"\nvariant = "openvino:int8-static"\nreference = "openvino:fp32"\n'
                   'max_ratio = 0.5\nhost_class = "avx1024"\n')
    rc = main(["check", "--profile", str(bad), "--results", str(AVX2_STUDY)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "'avx1024' is not a host class" in err[0]


# --------------------------------------------------------------------------- peaks
def test_no_record_is_above_the_peak_of_its_precision():
    """The recorded AVX2 run had OpenVINO int8 at 100.5 % of an under-measured int8 peak: the peak
    is raised to what the host was seen to do, and the record says 100 %, never more."""
    doc = study()
    peaks = {int(t): {p: dict(pk) for p, pk in pp.items()} for t, pp in doc["host"]["gemm_peaks"].items()}
    records = []
    for r in doc["results"]:
        rec = BenchRecord(arch=r["arch"], preset="edge", runtime=r["runtime"], precision=r["precision"],
                          threads=r["threads"], batch=1)
        rec.p50_ms, rec.gflops_per_s = r["p50_ms"], r["gflops_per_s"]
        rec.peak_precision = "int8" if r["precision"].startswith("int8") else r["precision"]
        records.append(rec)
    notes = []
    hold_peaks(records, peaks, notes.append, witnesses={(r.arch, r.runtime, r.precision) for r in records})
    assert all(r.peak_fraction <= 1.0 for r in records)
    ov = next(r for r in records if (r.runtime, r.precision, r.threads) == ("openvino", "int8-static", 1))
    assert ov.peak_fraction == 1.0 and "openvino:int8-static" in peaks[1]["int8"]["kernel"]
    assert peaks[1]["int8"]["measured_gflops_per_s"] == pytest.approx(101.636)
    assert len(notes) == 1 and "raised" in notes[0]


def test_gemm_calibration_drops_a_slow_kernel_at_its_probe_and_keeps_to_its_budget():
    """Fake kernels on a fake clock: a reference-speed int8 kernel (torch._int_mm on AVX2 ran at
    1-2.5 GFLOP/s) costs one probe call, not seconds per size; nothing runs past the budget."""
    from drift_edge.bench.gemm import calibrate
    now = [0.0]
    rate = {"fast fp32": 100e9, "fast int8": 200e9, "slow int8": 2e9}      # FLOP/s

    def clock():
        return now[0]

    def kernels(prec, n, threads):
        names = ["fast fp32"] if prec == "fp32" else ["fast int8", "slow int8"]

        def make(name):
            def fn():
                now[0] += 2 * n ** 3 / rate[name]
            return lambda: fn
        return [(name, make(name)) for name in names]

    peaks, errors, seconds = calibrate(["fp32", "int8"], [1024, 2048], 1, repeats=10, budget_s=10.0,
                                       kernels=kernels, clock=clock)
    assert peaks["fp32"]["kernel"] == "fast fp32" and peaks["int8"]["kernel"] == "fast int8"
    assert peaks["int8"]["gflops_per_s"] == pytest.approx(200.0)
    assert "not a fast kernel" in errors["slow int8@1024"] and "slow int8@2048" in errors
    assert seconds <= 10.0 + 2 * 2048 ** 3 / 100e9      # at most one call past the budget


def test_gemm_calibration_out_of_time_says_so():
    from drift_edge.bench.gemm import calibrate
    now = [0.0]

    def kernels(prec, n, threads):
        def fn():
            now[0] += 1.0
        return [(f"k {prec}", lambda: fn)]
    peaks, errors, _ = calibrate(["fp32", "int8"], [1024], 1, repeats=3, budget_s=2.5, kernels=kernels,
                                 clock=lambda: now[0], max_first_s=5.0, probe_n=1024)
    assert "fp32" in peaks and "int8" not in peaks and "budget was spent" in errors["k int8@1024"]
