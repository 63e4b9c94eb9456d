"""Real captures: MicaSense band TIFFs, .npy/.npz cubes, a CSV index or an .npz dataset.

Layouts (a ``<sequence>`` is one oil-addition stage / acquisition run; its id is
``<class>/<sequence>``):

- ``root/<class>/<sequence>/IMG_<capture>_<band>.tif`` with ``band`` 1..B, one 16-bit TIFF
  per band (MicaSense naming), read with tifffile;
- ``root/<class>/<sequence>/*.npy|*.npz``: one cube ``H x W x B`` per file (npz: the only
  array, or the one named ``cube``);
- a CSV with a header ``capture,label,sequence``; ``capture`` is a TIFF capture prefix
  (``.../IMG_0001`` -> ``IMG_0001_1.tif`` ...) or a cube file, relative to the CSV's folder;
- one ``.npz`` dataset with ``X`` ``[N, H, W, B]``, ``y`` (int), ``sequences`` and optionally
  ``class_names``.

Scaling: ``uint16`` DN are divided by 65535 (reflectance-scaled, the models' input
convention); float cubes are taken as already scaled. Other dtypes, missing bands,
mismatched sizes, NaN/Inf and all-zero bands raise ``BadInput`` naming the capture.
Every image is brought to the model's input size by area (downsizing) or bilinear
(upsizing) interpolation, or by a centre crop (``fit="crop"``, when large enough).
"""
from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import BadInput

DN_MAX = 65535.0
_TIF = re.compile(r"^(?P<prefix>.+)_(?P<band>\d+)\.tiff?$", re.IGNORECASE)
_CUBE_EXT = (".npy", ".npz")


def _scale(arr: np.ndarray, name: str) -> np.ndarray:
    if arr.dtype == np.uint16:
        out = arr.astype(np.float32) / np.float32(DN_MAX)
    elif arr.dtype in (np.float32, np.float64):
        out = arr.astype(np.float32)
    else:
        raise BadInput(f"capture {name}: dtype {arr.dtype} not supported (need uint16 DN or float32/64 "
                       "reflectance-scaled)")
    if not np.isfinite(out).all():
        raise BadInput(f"capture {name}: contains NaN or Inf values")
    return out


def _check_cube(cube: np.ndarray, n_bands: int, name: str) -> np.ndarray:
    """Validate a [B, H, W] float cube."""
    if cube.ndim != 3 or cube.shape[0] != n_bands:
        raise BadInput(f"capture {name}: expected {n_bands} bands, got array of shape {list(cube.shape)}")
    zero = [i + 1 for i in range(n_bands) if not np.any(cube[i])]
    if zero:
        raise BadInput(f"capture {name}: band(s) {zero} are all zero (dead or missing data)")
    return cube


def read_tiff_capture(prefix: Path, n_bands: int) -> np.ndarray:
    """Read ``<prefix>_1.tif`` .. ``<prefix>_B.tif`` into a [B, H, W] float32 cube."""
    import tifffile

    name = str(prefix)
    bands = []
    for b in range(1, n_bands + 1):
        path = next((p for p in (Path(f"{prefix}_{b}.tif"), Path(f"{prefix}_{b}.tiff")) if p.is_file()), None)
        if path is None:
            raise BadInput(f"capture {name}: band file {Path(prefix).name}_{b}.tif is missing")
        try:
            img = tifffile.imread(str(path))
        except Exception as e:  # noqa: BLE001 - tifffile raises several types on bad files
            raise BadInput(f"capture {name}: cannot read {path.name} ({type(e).__name__})") from None
        if img.ndim != 2:
            raise BadInput(f"capture {name}: {path.name} is not a single-band image (shape {list(img.shape)})")
        if img.dtype != np.uint16:
            raise BadInput(f"capture {name}: {path.name} has dtype {img.dtype}; MicaSense band TIFFs are uint16")
        if bands and img.shape != bands[0].shape:
            raise BadInput(f"capture {name}: {path.name} is {img.shape[1]}x{img.shape[0]}, band 1 is "
                           f"{bands[0].shape[1]}x{bands[0].shape[0]}")
        bands.append(img)
    return _check_cube(_scale(np.stack(bands), name), n_bands, name)


def read_cube(path: Path, n_bands: int) -> np.ndarray:
    """Read an ``H x W x B`` .npy/.npz cube into [B, H, W] float32."""
    name = str(path)
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        else:
            with np.load(path, allow_pickle=False) as z:
                keys = list(z.keys())
                key = "cube" if "cube" in keys else (keys[0] if len(keys) == 1 else None)
                if key is None:
                    raise BadInput(f"capture {name}: npz holds {keys}; name the cube array 'cube'")
                arr = z[key]
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - corrupt, pickled or truncated arrays
        raise BadInput(f"capture {name}: cannot read ({type(e).__name__})") from None
    if arr.ndim != 3 or arr.shape[2] != n_bands:
        raise BadInput(f"capture {name}: expected an H x W x {n_bands} cube, got shape {list(arr.shape)}")
    return _check_cube(_scale(np.ascontiguousarray(np.moveaxis(arr, 2, 0)), name), n_bands, name)


def fit_size(cube: np.ndarray, size, fit: str = "resize", name: str = "") -> np.ndarray:
    """Bring [B, H, W] to ``size``: area/bilinear interpolation, or a centre crop."""
    h, w = int(size[0]), int(size[1])
    if cube.shape[1:] == (h, w):
        return cube
    if fit == "crop":
        if cube.shape[1] < h or cube.shape[2] < w:
            raise BadInput(f"capture {name}: {cube.shape[2]}x{cube.shape[1]} is smaller than the "
                           f"{w}x{h} crop; use fit='resize'")
        y0, x0 = (cube.shape[1] - h) // 2, (cube.shape[2] - w) // 2
        return np.ascontiguousarray(cube[:, y0:y0 + h, x0:x0 + w])
    if fit != "resize":
        raise BadInput(f"fit must be 'resize' or 'crop', got {fit!r}")
    t = torch.from_numpy(cube)[None]
    down = cube.shape[1] >= h and cube.shape[2] >= w
    out = F.interpolate(t, size=(h, w), mode="area") if down else \
        F.interpolate(t, size=(h, w), mode="bilinear", align_corners=False)
    return out[0].numpy()


def _items_from_tree(root: Path):
    items = []
    for cls_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for seq_dir in sorted(p for p in cls_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            seq = f"{cls_dir.name}/{seq_dir.name}"
            prefixes = set()
            for f in sorted(seq_dir.iterdir()):
                m = _TIF.match(f.name)
                if m:
                    prefixes.add(seq_dir / m.group("prefix"))
                elif f.suffix in _CUBE_EXT:
                    items.append((f, cls_dir.name, seq))
            items.extend((p, cls_dir.name, seq) for p in sorted(prefixes))
    if not items:
        raise BadInput(f"{root}: no captures found; expected root/<class>/<sequence>/IMG_<n>_<band>.tif "
                       "or .npy/.npz cubes")
    return items


def _items_from_csv(path: Path):
    """The rows of a captures CSV, read as a stream (a row at a time; only the three fields are
    kept), each checked as it is read."""
    need = {"capture", "label", "sequence"}
    items = []
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if not reader.fieldnames or not need <= set(reader.fieldnames):
                raise BadInput(f"{path}: CSV needs a header with columns capture,label,sequence")
            for i, r in enumerate(reader, start=2):
                if not all((r.get(k) or "").strip() for k in need):
                    raise BadInput(f"{path}: line {i} has an empty capture, label or sequence")
                cap = Path(r["capture"].strip())
                items.append((cap if cap.is_absolute() else path.parent / cap, r["label"].strip(),
                              r["sequence"].strip()))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise BadInput(f"{path}: cannot read CSV ({type(e).__name__})") from None
    if not items:
        raise BadInput(f"{path}: CSV has a header but no row")
    return items


def _check_memory(n: int, cfg, path: Path) -> None:
    """Refuse, before any capture is read, a dataset whose arrays would not fit in half of the
    memory available now (the model's input size x bands x 4 bytes per sample)."""
    need = n * cfg.n_bands * int(np.prod(cfg.input_size)) * 4
    try:
        import psutil
        avail = psutil.virtual_memory().available
    except Exception:  # noqa: BLE001 - no psutil reading: no limit beyond what numpy can allocate
        return
    if need > avail // 2:
        raise BadInput(f"{path}: {n:,} captures need {need / 2**30:.1f} GiB as float32 {cfg.n_bands}x"
                       f"{cfg.input_size[0]}x{cfg.input_size[1]} arrays, more than half the {avail / 2**30:.1f} "
                       "GiB available; split the list or train on a subset")


def _read_item(p: Path, n_bands: int) -> np.ndarray:
    return read_cube(p, n_bands) if p.suffix in _CUBE_EXT else read_tiff_capture(p, n_bands)


def _load_npz_dataset(path: Path, cfg, fit: str):
    try:
        with np.load(path, allow_pickle=False) as z:
            if "X" not in z or "y" not in z:
                return None
            if "sequences" not in z:
                raise BadInput(f"{path}: an .npz dataset needs 'sequences' (per-sample sequence ids) next "
                               "to X and y, for the sequence-level split")
            X, y, seqs = z["X"], z["y"], z["sequences"].astype(str)
            names = None
            if "class_names" in z:
                cn = z["class_names"]
                if cn.ndim != 1:
                    raise BadInput(f"{path}: class_names must be a 1-D list of names, got shape {list(cn.shape)}")
                names = [str(c) for c in cn]
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001
        raise BadInput(f"{path}: cannot read npz dataset ({type(e).__name__})") from None
    if X.ndim != 4 or X.shape[3] != cfg.n_bands:
        raise BadInput(f"{path}: expected X [N, H, W, {cfg.n_bands}], got X {list(X.shape)}")
    if y.ndim != 1 or seqs.ndim != 1:
        raise BadInput(f"{path}: y and sequences must be 1-D, one entry per sample; got y {list(y.shape)}, "
                       f"sequences {list(seqs.shape)}")
    if len(y) != len(X) or len(seqs) != len(X):
        raise BadInput(f"{path}: expected X [N, H, W, {cfg.n_bands}] with matching y and sequences, got "
                       f"X {list(X.shape)}, y {len(y)}, sequences {len(seqs)}")
    if len(X) == 0:
        raise BadInput(f"{path}: the dataset is empty (X has 0 samples); give at least two sequences of "
                       "at least two classes")
    if X.shape[1] < 1 or X.shape[2] < 1:
        raise BadInput(f"{path}: X has empty images ({X.shape[1]}x{X.shape[2]})")
    if not np.issubdtype(y.dtype, np.integer) or y.min() < 0:
        raise BadInput(f"{path}: y must hold non-negative integer class indices")
    if names is not None and (len(names) != len(set(names)) or not all(names)):
        raise BadInput(f"{path}: class_names must be distinct, non-empty names, got {names}")
    names = names or [f"class_{i}" for i in range(int(y.max()) + 1)]
    if y.max() >= len(names):
        raise BadInput(f"{path}: label {int(y.max())} has no class name ({len(names)} given)")
    if len(np.unique(y)) < 2:
        raise BadInput(f"{path}: every sample has class {names[int(y[0])]!r}; training and evaluation need at "
                       "least two classes")
    cubes = [fit_size(_check_cube(_scale(np.ascontiguousarray(np.moveaxis(X[i], 2, 0)), f"{path}[{i}]"),
                                  cfg.n_bands, f"{path}[{i}]"), cfg.input_size, fit, f"{path}[{i}]")
             for i in range(len(X))]
    return np.stack(cubes).astype(np.float32), y.astype(np.int64), seqs, names


def load_captures(path, cfg, fit: str = "resize"):
    """Load every capture under ``path``: ``(X [N, B, H, W] float32, y int64, sequences, class_names)``.

    Class indices follow the sorted class names."""
    path = Path(path)
    if not path.exists():
        raise BadInput(f"data path {path} does not exist (use 'synthetic' or a capture folder, CSV or .npz)")
    if path.is_file() and path.suffix == ".npz":
        ds = _load_npz_dataset(path, cfg, fit)
        if ds is not None:
            return ds
        raise BadInput(f"{path}: a single .npz must be a dataset with X, y and sequences")
    if path.is_file() and path.suffix == ".npy":
        raise BadInput(f"{path}: a single .npy cube has no labels; put cubes in root/<class>/<sequence>/ "
                       "or use an .npz dataset with X, y, sequences")
    if path.is_file() and path.suffix.lower() == ".csv":
        items = _items_from_csv(path)
    elif path.is_dir():
        items = _items_from_tree(path)
    else:
        raise BadInput(f"data path {path}: expected a folder, a .csv or an .npz dataset")
    names = sorted({lab for _, lab, _ in items})
    if len(names) < 2:
        raise BadInput(f"{path}: found only class {names}; training and evaluation need at least two classes")
    _check_memory(len(items), cfg, path)
    X = np.empty((len(items), cfg.n_bands, *cfg.input_size), np.float32)    # filled in place: no second copy
    from tqdm import tqdm
    bar = tqdm(items, desc=f"reading {path.name}", unit="capture", file=sys.stderr, leave=False,
               disable=len(items) < 1000 or not sys.stderr.isatty(), mininterval=1.0)
    for i, (p, _, _) in enumerate(bar):
        X[i] = fit_size(_read_item(p, cfg.n_bands), cfg.input_size, fit, str(p))
    index = {lab: k for k, lab in enumerate(names)}
    y = np.array([index[lab] for _, lab, _ in items], np.int64)
    seqs = np.array([s for _, _, s in items])
    return X, y, seqs, names
