import numpy as np
import pytest
import tifffile

from drift_edge.cli import main
from drift_edge.data import load_split
from drift_edge.data.captures import fit_size, load_captures
from drift_edge.errors import BadInput
from drift_edge.models import make_config

CFG = make_config("drift", "tiny")   # 6 bands, 32x32


def _write_capture(folder, cap, value, shape=(40, 48), n_bands=6, dtype=np.uint16, skip=None):
    folder.mkdir(parents=True, exist_ok=True)
    for b in range(1, n_bands + 1):
        if b == skip:
            continue
        img = np.full(shape, value * b, dtype=dtype)
        tifffile.imwrite(folder / f"IMG_{cap:04d}_{b}.tif", img)


def _tree(root, n_seq=5, caps=2):
    for cls, base in (("oil", 1000), ("soil", 3000)):
        for s in range(n_seq):
            for c in range(caps):
                _write_capture(root / cls / f"stage{s}", c, base + s)
    return root


def test_tiff_tree_is_loaded_scaled_and_resized(tmp_path):
    root = _tree(tmp_path / "caps")
    x, y, seqs, names = load_captures(root, CFG)
    assert x.shape == (20, 6, 32, 32) and x.dtype == np.float32
    assert names == ["oil", "soil"] and list(np.bincount(y)) == [10, 10]
    assert seqs[0] == "oil/stage0" and len(set(seqs)) == 10
    # constant images: area resize keeps the value; DN / 65535 scaling, band b holds value * b
    assert np.allclose(x[0, 2], 1000 * 3 / 65535.0, atol=1e-6)


def test_csv_index_and_cubes(tmp_path):
    root = tmp_path / "d"
    rows = ["capture,label,sequence"]
    for i in range(6):
        _write_capture(root / "tif", i, 500 + i)
        rows.append(f"tif/IMG_{i:04d},{'oil' if i % 2 else 'soil'},run{i // 2}")
    cube = np.random.default_rng(0).random((20, 20, 6)).astype(np.float32) + 0.1
    np.save(root / "cube.npy", cube)
    rows.append("cube.npy,soil,run9")
    (root / "index.csv").write_text("\n".join(rows) + "\n")
    x, y, seqs, names = load_captures(root / "index.csv", CFG)
    assert x.shape == (7, 6, 32, 32) and names == ["oil", "soil"]
    assert list(seqs[:2]) == ["run0", "run0"]
    # upsized bilinear from 20x20: mean stays close
    assert abs(x[-1].mean() - cube.mean()) < 0.02


def test_npz_cubes_in_tree_and_npz_dataset(tmp_path):
    rng = np.random.default_rng(1)
    for cls in ("dry", "wet"):
        for s in range(3):
            d = tmp_path / "t" / cls / f"s{s}"
            d.mkdir(parents=True)
            np.savez(d / "a.npz", cube=rng.integers(1, 60000, (32, 32, 6)).astype(np.uint16))
    x, y, seqs, names = load_captures(tmp_path / "t", CFG)
    assert x.shape == (6, 6, 32, 32) and names == ["dry", "wet"] and x.max() <= 1.0
    X = rng.integers(1, 65535, (12, 32, 32, 6)).astype(np.uint16)
    np.savez(tmp_path / "ds.npz", X=X, y=np.arange(12) % 2, sequences=np.array([f"q{i // 2}" for i in range(12)]),
             class_names=np.array(["soil", "oil"]))
    x, y, seqs, names = load_captures(tmp_path / "ds.npz", CFG)
    assert names == ["soil", "oil"] and np.allclose(x[3], np.moveaxis(X[3], 2, 0) / 65535.0)


def test_load_split_on_captures_is_sequence_disjoint(tmp_path):
    root = _tree(tmp_path / "caps")
    _, ytr, a = load_split(str(root), CFG, "train")
    _, yte, b = load_split(str(root), CFG, "test")
    assert not set(a["sequences"]) & set(b["sequences"])
    assert len(ytr) + len(yte) == 20 and set(yte) == {0, 1}
    _, ysub, _ = load_split(str(root), CFG, "train", n_samples=5)
    assert len(ysub) == 5


def test_center_crop_and_resize():
    cube = np.arange(6 * 40 * 40, dtype=np.float32).reshape(6, 40, 40)
    assert np.array_equal(fit_size(cube, (32, 32), "crop"), cube[:, 4:36, 4:36])
    assert fit_size(cube, (32, 32)).shape == (6, 32, 32)
    with pytest.raises(BadInput, match="smaller"):
        fit_size(cube[:, :20, :20], (32, 32), "crop")


@pytest.mark.parametrize("case,match", [
    ("missing", "IMG_0000_4.tif is missing"),
    ("sizes", "band 1 is"),
    ("dtype", "dtype float32"),
    ("zero", "all zero"),
    ("nan", "NaN"),
    ("npydtype", "dtype int8"),
])
def test_bad_captures_name_the_capture(tmp_path, case, match):
    root = _tree(tmp_path / "caps", n_seq=2, caps=1)
    bad = root / "oil" / "stage1"
    if case == "missing":
        for f in bad.iterdir():
            f.unlink()
        _write_capture(bad, 0, 7, skip=4)
    elif case == "sizes":
        tifffile.imwrite(bad / "IMG_0000_3.tif", np.ones((30, 30), np.uint16))
    elif case == "dtype":
        tifffile.imwrite(bad / "IMG_0000_2.tif", np.ones((40, 48), np.float32))
    elif case == "zero":
        tifffile.imwrite(bad / "IMG_0000_5.tif", np.zeros((40, 48), np.uint16))
    elif case == "nan":
        c = np.ones((32, 32, 6), np.float32)
        c[3, 3, 2] = np.nan
        np.save(bad / "c.npy", c)
    elif case == "npydtype":
        np.save(bad / "c.npy", np.ones((32, 32, 6), np.int8))
    with pytest.raises(BadInput, match=match) as ei:
        load_captures(root, CFG)
    assert "stage1" in str(ei.value)


def test_cli_bad_data_exits_2_and_writes_nothing(tmp_path, capsys):
    root = _tree(tmp_path / "caps", n_seq=2, caps=1)
    tifffile.imwrite(root / "oil" / "stage0" / "IMG_0000_6.tif", np.zeros((40, 48), np.uint16))
    out = tmp_path / "ck"
    rc = main(["train", "--preset", "tiny", "--arch", "raw-only", "--seeds", "42", "--epochs", "1",
               "--data", str(root), "--out", str(out), "--json", str(tmp_path / "r.json"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "IMG_0000" in err[0] and "all zero" in err[0]
    assert not out.exists() and not (tmp_path / "r.json").exists()
    assert main(["train", "--data", str(tmp_path / "nope"), "--no-progress"]) == 2


def test_a_million_row_csv_is_refused_before_any_capture_is_read(tmp_path, monkeypatch):
    """Read as a stream and sized before reading: its arrays would need more than half the memory
    available (made small here), so nothing is read or allocated."""
    cfg = make_config("raw-only", "tiny")
    np.save(tmp_path / "c.npy", np.zeros((32, 32, cfg.n_bands), np.uint16))
    with open(tmp_path / "index.csv", "w") as f:
        f.write("capture,label,sequence\n")
        for i in range(1_000_000):
            f.write(f"c.npy,{'oil' if i % 2 else 'soil'},s{i // 100}\n")
    import psutil
    monkeypatch.setattr(psutil, "virtual_memory", lambda: type("VM", (), {"available": 8 << 30})())
    read = []
    monkeypatch.setattr("drift_edge.data.captures._read_item", lambda p, n: read.append(p))
    with pytest.raises(BadInput, match=r"1,000,000 captures need 22\.9 GiB .* more than half the 8\.0 GiB"):
        load_captures(tmp_path / "index.csv", cfg)
    assert read == []
