"""Deployment report built from a real tiny export + quick bench that this module produces itself."""
import base64
import copy
import json
import re
import shutil
import subprocess
from datetime import date
from pathlib import Path

import numpy as np
import pytest

from drift_edge.cli import main
from drift_edge.errors import BadInput
from drift_edge.report import build_report, default_name
from drift_edge.report.formatting import fmt_ms

from builders import report_bench_doc
from builders import REPORT_ARCHS as ARCHS

VARIANTS = ["torch:fp32", "torchscript:fp32", "onnxruntime:fp32", "torchscript:int8-static", "onnxruntime:int8-static"]




@pytest.fixture(scope="module")
def bench(tiny_exports, tmp_path_factory):
    """Two architectures of the session's random-init tiny exports (fp32 + static int8, copied),
    with a bench document of known latencies."""
    root = tmp_path_factory.mktemp("report-bench")
    exports = root / "exports"
    for arch in ARCHS:
        shutil.copytree(tiny_exports / "tiny" / arch, exports / "tiny" / arch)
    doc = report_bench_doc(exports)
    path = root / "bench.json"
    path.write_text(json.dumps(doc))
    return {"root": root, "exports": exports, "json": path, "doc": doc}


def _profile(path: Path, name: str, p50_ms: float) -> Path:
    variants = ", ".join(f'"{v}"' for v in VARIANTS)
    path.write_text(f'''name = "{name}"
preset = "tiny"
threads = [1]
archs = ["raw-only", "drift"]
variants = [{variants}]

[[budgets]]
kind = "absolute"
name = "{name}-int8"
arch = "*"
variant = "onnxruntime:int8-static"
p50_ms = {p50_ms}

[[budgets]]
kind = "accuracy"
arch = "*"
variant = "onnxruntime:int8-static"
max_drop_pts = 1.0
''')
    return path


@pytest.fixture(scope="module")
def report(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    profiles = [str(_profile(bench["root"] / "roomy.toml", "roomy", 10000.0)),
                str(_profile(bench["root"] / "impossible.toml", "impossible", 0.0001))]
    d = build_report([bench["json"]], bench["exports"], out, "tiny-test", profiles=profiles)
    return d


def test_report_files_and_merged_results(bench, report):
    assert report.name == "tiny-test" and report.is_dir()
    for f in ("report.md", "index.html", "results.json", "latency_threads.png", "pareto.png", "speedup.png", "size.png"):
        assert (report / f).is_file() and (report / f).stat().st_size > 0, f
    assert not [p for p in report.parent.iterdir() if p.name.startswith(".")]  # no staging left behind
    merged = json.loads((report / "results.json").read_text())
    assert len(merged["results"]) == len(bench["doc"]["results"]) > 0
    assert len(merged["hosts"]) == 1
    (key,) = merged["hosts"]
    assert all(r["host"] == key for r in merged["results"])
    assert set(merged["manifests"]) == {f"tiny/{a}" for a in ARCHS}
    assert merged["report"]["random_init"] == sorted(f"tiny/{a}" for a in ARCHS)


def test_markdown_tables_carry_measured_numbers(bench, report):
    md = (report / "report.md").read_text()
    assert "RANDOM-INIT WEIGHTS" in md
    for arch in ARCHS:   # every per-architecture table of a random-init export says so in its title
        assert f"**{arch} (tiny) — RANDOM-INIT WEIGHTS: agreement, KL and cosine only**" in md
    # every successful measurement's p50 / p90 appears in its table
    for r in bench["doc"]["results"]:
        if r["status"] == "ok":
            assert f"{fmt_ms(r['p50_ms'])} / {fmt_ms(r['p90_ms'])}" in md, r["variant"]
    # the manifests' sizes and int8 MAC shares reach the table
    m = json.loads((bench["exports"] / "tiny" / "drift" / "manifest.json").read_text())
    static = next(a for a in m["artifacts"] if a["runtime"] == "onnxruntime" and a["precision"] == "int8-static")
    row = next(line for line in md.splitlines()
               if line.startswith("| ONNX Runtime | int8-static |") and f"{static['bytes'] / 1e3:.2f} kB" in line)
    assert f"{100 * static['int8_mac_share']:.0f} %" in row
    assert "n/a (random)" in row  # no accuracy shown for untrained weights
    # the paper's figures, labelled as such
    assert "published, Intel i7-10700, not measured here" in md
    assert "180.77" in md and "71.21" in md and "94.50" in md and "48.67M" in md
    # host and trust
    host = bench["doc"]["host"]
    assert host["cpu_model"] in md and f"torch {host['versions']['torch']}" in md
    assert ("flagged noisy" in md) == any(r.get("noisy") for r in bench["doc"]["results"])


def test_recommendations_from_profiles(bench, report):
    merged = json.loads((report / "results.json").read_text())
    recs = {(r["profile"], r["choice"]["arch"]): r for r in merged["recommendations"]}
    assert {p for p, _ in recs} == {"roomy", "impossible"} and len(merged["recommendations"]) == 4
    allowed = {tuple(v.split(":")) for v in VARIANTS}
    for arch in ARCHS:
        ok = [r for r in bench["doc"]["results"] if r["arch"] == arch and r["status"] == "ok"
              and (r["runtime"], r["precision"]) in allowed and r["threads"] == 1]   # the profiles' threads
        fastest = min(ok, key=lambda r: r["p50_ms"])
        roomy = recs[("roomy", arch)]
        assert roomy["meets"] and roomy["latency_only"]
        assert (roomy["choice"]["runtime"], roomy["choice"]["precision"]) == (fastest["runtime"], fastest["precision"])
        assert roomy["choice"]["p50_ms"] == pytest.approx(fastest["p50_ms"])
        imp = recs[("impossible", arch)]
        assert not imp["meets"] and imp["choice"]["p50_ms"] == pytest.approx(fastest["p50_ms"])
        assert imp["over_budget_ms"] == pytest.approx(fastest["p50_ms"] - 0.0001)
    md = (report / "report.md").read_text()
    assert "latency only: random-init weights, accuracy cannot be judged" in md
    assert "NONE MEETS" in md and "over budget" in md


def test_relative_budgets_exclude_breaking_variants(bench, tmp_path):
    """A profile whose relative budgets every compiled variant breaks (ratio to eager <= 1e-6):
    judged by drift_edge.check, so the only variant left is eager torch fp32."""
    others = [v for v in VARIANTS if v != "torch:fp32"]
    prof = tmp_path / "rel.toml"
    prof.write_text(f'''name = "rel"
preset = "tiny"
threads = [1]
archs = ["raw-only", "drift"]
variants = [{", ".join(f'"{v}"' for v in VARIANTS)}]

[[budgets]]
kind = "relative"
name = "vs eager"
variant = [{", ".join(f'"{v}"' for v in others)}]
reference = "torch:fp32"
max_ratio = 0.000001
''')
    d = build_report([bench["json"]], bench["exports"], tmp_path / "r", "rel", profiles=[str(prof)])
    recs = json.loads((d / "results.json").read_text())["recommendations"]
    assert len(recs) == 2
    for r in recs:
        assert r["meets"] and r["latency_budget_ms"] is None
        assert (r["choice"]["runtime"], r["choice"]["precision"]) == ("torch", "fp32")
    assert "no absolute latency budget" in (d / "report.md").read_text()


def test_html_is_self_contained(report):
    html = (report / "index.html").read_text()
    assert "<script" not in html.lower() and "@import" not in html and "@font-face" not in html
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:|#)""", html)
    assert "url(" not in html
    imgs = re.findall(r'<img[^>]*src="([^"]+)"', html)
    assert len(imgs) == 4
    for src in imgs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'class="banner danger"' in html and "RANDOM-INIT WEIGHTS" in html


def test_plots_are_real_images(report):
    import matplotlib.image as mpimg
    for f in ("latency_threads.png", "pareto.png", "speedup.png", "size.png"):
        img = mpimg.imread(report / f)
        assert img.shape[0] > 200 and img.shape[1] > 300
        rgb = (img[..., :3] * 255).astype(np.uint32)
        colours = np.unique((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2])
        assert len(colours) > 20, f


def test_merge_two_hosts(bench, tmp_path):
    from drift_edge.report.merge import host_key
    other = copy.deepcopy(bench["doc"])
    other["host"]["hostname"] = "edge-box-2"
    other["host"]["cpu_model"] = "Made-up ARM Cortex-A76"
    for r in other["results"]:
        r["p50_ms"] = r["p50_ms"] * 3 if r["p50_ms"] else r["p50_ms"]
    p2 = tmp_path / "other.json"
    p2.write_text(json.dumps(other))
    d = build_report([bench["json"], p2], bench["exports"], tmp_path / "reports", "two-hosts",
                     profiles=[{"profile": "plain", "latency_budget_ms": 10000.0, "accuracy_tolerance_pts": 1.0}])
    merged = json.loads((d / "results.json").read_text())
    first, second = host_key(bench["doc"]["host"]), host_key(other["host"])
    assert second.startswith("Made-up ARM Cortex-A76 (") and first != second
    assert len(merged["hosts"]) == 2 and second in merged["hosts"]
    assert merged["hosts"][second]["cpu_model"] == "Made-up ARM Cortex-A76"
    assert len(merged["results"]) == 2 * len(bench["doc"]["results"])
    assert sum(r["host"] == second for r in merged["results"]) == len(bench["doc"]["results"])
    md = (d / "report.md").read_text()
    for arch in ARCHS:
        assert f"**{arch} (tiny) on {second} — RANDOM-INIT" in md and f"**{arch} (tiny) on {first} — RANDOM" in md
    recs = merged["recommendations"]
    assert {r["host"] for r in recs} == {first, second}
    by_host = {r["host"]: r["choice"]["p50_ms"] for r in recs}
    assert by_host[second] == pytest.approx(3 * by_host[first])


def test_failed_build_keeps_previous_report(report, bench, tmp_path, monkeypatch):
    import drift_edge.report.build as rep      # where the report is put together
    d = tmp_path / "keep"
    shutil.copytree(report, d)                       # a report drift-edge wrote (its marker included)
    before = (d / "report.md").read_text()

    def boom(*a, **k):
        raise RuntimeError("plot failure")
    monkeypatch.setattr(rep, "make_plots", boom)
    with pytest.raises(RuntimeError):
        build_report([bench["json"]], bench["exports"], tmp_path, "keep")
    assert (d / "report.md").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep"]


def test_cli_report(bench, tmp_path, capsys):
    rc = main(["report", "--results", str(bench["json"]), "--exports", str(bench["exports"]),
               "--out", str(tmp_path), "--name", "cli"])
    assert rc == 0
    out = capsys.readouterr().out
    assert f"file://{(tmp_path / 'cli' / 'index.html').resolve()}" in out
    assert (tmp_path / "cli" / "index.html").is_file()


def test_default_report_name_is_preset_and_date():
    merged = {"results": [{"preset": "tiny"}, {"preset": "edge"}, {"preset": "tiny"}]}
    assert default_name(merged, date(2026, 3, 1)) == "edge+tiny-2026-03-01"
    assert default_name({"results": []}, date(2026, 3, 1)) == "report-2026-03-01"


def test_cli_bad_input(bench, tmp_path, capsys):
    assert main(["report", "--results", str(tmp_path / "missing.json"), "--out", str(tmp_path)]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 7, "host": {}, "results": []}')
    assert main(["report", "--results", str(bad), "--out", str(tmp_path)]) == 2
    assert "schema_version" in capsys.readouterr().err
    assert main(["report", "--results", str(bench["json"]), "--out", str(tmp_path), "--name", "../x"]) == 2
    with pytest.raises(BadInput):
        build_report([bench["json"]], tmp_path / "no-exports", tmp_path, "x")


@pytest.mark.slow
def test_real_quick_bench_reaches_the_report(bench, tmp_path):
    """The bench -> report seam end to end: each architecture's variants timed in fresh processes
    (quick mode, 1 thread), then reported; every measured p50 / p90 is in the markdown."""
    from drift_edge.bench import run_bench
    doc = run_bench(exports=bench["exports"], preset="tiny", archs=",".join(ARCHS), threads=[1], mode="quick",
                    progress=False, gemm=False)
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(doc))
    d = build_report([path], bench["exports"], tmp_path / "reports", "real",
                     profiles=[str(_profile(tmp_path / "roomy.toml", "roomy", 10000.0))])
    md = (d / "report.md").read_text()
    ok = [r for r in doc["results"] if r["status"] == "ok"]
    assert {r["runtime"] for r in ok} >= {"torch", "torchscript", "onnxruntime"}
    for r in ok:
        assert f"{fmt_ms(r['p50_ms'])} / {fmt_ms(r['p90_ms'])}" in md, r["variant"]
    recs = json.loads((d / "results.json").read_text())["recommendations"]
    assert len(recs) == len(ARCHS) and all(r["meets"] and r["latency_only"] for r in recs)


@pytest.mark.slow
def test_html_renders_in_headless_chromium(report, tmp_path):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium); .ci/run installs it")
    import matplotlib.image as mpimg
    png = tmp_path / "shot.png"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={png}", "--window-size=1280,2000",
           (report / "index.html").resolve().as_uri()]
    subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    img = mpimg.imread(png)
    assert img.shape[:2] == (2000, 1280)
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    colours = np.unique(rgb, axis=0)
    assert len(colours) > 200, f"only {len(colours)} distinct colours: blank page?"
    # the red random-init banner is drawn near the top
    top = (img[:400, :, :3] * 255).astype(int)
    reddish = (top[..., 0] > 180) & (top[..., 1] < 120) & (top[..., 2] < 120)
    assert reddish.sum() > 100
