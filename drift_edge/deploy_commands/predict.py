"""``drift-edge-deploy predict``: classify the raw-band arrays of a ``.npy`` file with a verified
artifact, through :func:`drift_edge.runtime.load` and :meth:`~drift_edge.runtime.Classifier.predict`
(the Python API's own checks: band count, size, dtype, NaN/Inf, overflow)."""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import BadInput
from ._args import add_json, positive_int

NAME = "predict"
HELP = "classify the raw-band arrays of a .npy file with a verified export"
DESCRIPTION = ("Load ARTIFACT (an export folder, its manifest.json, or an artifact file of it: its sha256 is checked "
               "against the manifest) and classify --input, a .npy of float reflectance (DN / 65535) shaped "
               "[N, bands, H, W] (or [bands, H, W]); print one line per sample: index, class, probability.")
SCHEMA_VERSION = 1
#: the runtime of the slim install's one backend (deploy/pyproject.toml)
RUNTIME = "onnxruntime"


def add_arguments(p):
    p.add_argument("artifact", metavar="ARTIFACT", help="export folder, its manifest.json, or an artifact it lists")
    p.add_argument("--input", required=True, metavar="X.npy",
                   help="float raw-band arrays [N, bands, H, W] saved with numpy.save (no pickled objects)")
    p.add_argument("--precision", default=None,
                   help="from an export folder: the precision to load (fp32, int8-static, ...; default: fp32)")
    p.add_argument("--runtime", default=RUNTIME,
                   help=f"the runtime to load (default: {RUNTIME}, the one drift-edge-runtime ships; another "
                        "needs the full drift-edge)")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="intra-op threads (default: the runtime's own, all cores)")
    p.add_argument("--allow-failed", action="store_true",
                   help="also load an artifact whose export failed its accuracy tolerance (its integrity is "
                        "checked all the same)")
    add_json(p)


def read_array(path):
    """The numpy array of a ``.npy`` file, read without unpickling anything; only a regular file is
    read (a FIFO or device is refused from the opened file's own ``fstat``). BadInput in one
    line naming ``--input`` otherwise."""
    import stat

    import numpy as np

    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise BadInput(f"--input {p}: no such file; give the .npy of the arrays to classify") from None
    except OSError as e:
        raise BadInput(f"--input {p} cannot be read ({e.strerror or type(e).__name__})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise BadInput(f"--input {p} is not a regular file (a folder, FIFO, device or socket); give a .npy file")
    with os.fdopen(fd, "rb") as f:
        try:
            x = np.load(f, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise BadInput(f"--input {p} is not a .npy array drift-edge reads ({reason}); "
                           "save one with numpy.save(path, x)") from None
        if not isinstance(x, np.ndarray):       # an .npz archive: several arrays, not one
            x.close()
            raise BadInput(f"--input {p} is an .npz archive; give one array saved with numpy.save (.npy)")
    return x


def _load(args):
    from ..runtime import load
    try:
        return load(args.artifact, runtime=args.runtime, precision=args.precision, threads=args.threads,
                    allow_failed=args.allow_failed)
    except ModuleNotFoundError as e:
        # the slim wheel ships the ONNX Runtime backend only; in the full toolkit every backend is there
        if not (e.name or "").startswith("drift_edge.backends."):
            raise
        raise BadInput(f"{args.artifact}: the {args.runtime} backend ({e.name}) is not part of this installation: "
                       f"drift-edge-runtime runs ONNX Runtime artifacts only (--runtime {RUNTIME}, the default); "
                       "install drift-edge for the others") from None


def predictions(pred) -> list[dict]:
    """One ``{index, class, class_index, probability}`` per sample of a batch :class:`Prediction`."""
    return [{"index": i, "class": label, "class_index": int(k), "probability": float(pred.probabilities[i, k])}
            for i, (label, k) in enumerate(zip(pred.labels, pred.indices))]


def artifact_block(clf) -> dict:
    from ..fileio import sha256_file
    return {"path": str(clf.path), "sha256": clf.artifact.sha256 or sha256_file(clf.path),
            "runtime": clf.runtime, "precision": clf.precision, "verified": bool(clf.verified),
            "weights": (clf.manifest or clf.metadata or {}).get("weights")}


def run(args) -> int:
    import sys

    from ..backends import check_threads
    from ..fileio import atomic_write_json, check_output_file
    from ..hostinfo import host_class
    from ..mdtable import console

    check_threads(args.threads)                   # every flag before any work: the output, the threads, the input
    if args.json:
        check_output_file(args.json)
    x = read_array(args.input)
    clf = _load(args)
    if x.ndim == 3:                               # one image [bands, H, W]: a batch of one
        x = x[None]
    try:                                          # the Python API's checks, naming the flag
        x, _ = clf.check_input(x)
    except BadInput as e:
        raise BadInput(f"--input {args.input}: {e}") from None
    pred = clf.predict(x)                         # checks again: microseconds beside the model
    rows = predictions(pred)
    art = artifact_block(clf)
    if art["weights"] == "random-init":
        print(f"WARNING: {clf.path} holds RANDOM-INIT (untrained) weights: its predictions are meaningless",
              file=sys.stderr)
    if not clf.verified:
        print(f"WARNING: no manifest lists {clf.path}: its integrity is not verified (ad-hoc use only)",
              file=sys.stderr)
    print(f"{clf.path.name}: {clf.runtime} {clf.precision}, {'verified' if clf.verified else 'NOT verified'}, "
          f"{len(rows)} sample(s)")
    print(console(["index", "class", "probability"],
                  [[r["index"], r["class"], f"{r['probability']:.4f}"] for r in rows], align="rlr"))
    if args.json:
        atomic_write_json(args.json, {
            "schema_version": SCHEMA_VERSION, "artifact": art, "host": {"host_class": host_class()},
            "input": {"path": str(args.input), "shape": list(x.shape)}, "predictions": rows})
        print(f"wrote {args.json}")
    return 0
