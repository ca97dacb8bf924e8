"""Saved models: a weights file and a JSON sidecar, found again by a key of their config.

``<dir>/<key>.pt`` holds the torch state dict; ``<dir>/<key>.json`` its sidecar: the key, the
kind, the config and data that made it, the code version (git commit, sabench and torch
versions), training metrics and the SHA-256 of the weights file. The key is a hash of the kind
and of everything that changes the model, so a config asks for exactly one file. Loading checks
the sidecar, the checksum and the tensor shapes, and refuses with :class:`ModelError` on any
mismatch: a broken model is never silently replaced by an untrained one.

Models are looked up in ``baselines/models/`` (pretrained, committed) and then in
``outputs/models/`` (trained on demand).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

from sabench import __version__
from sabench.errors import ModelError
from sabench.io import atomic_write_bytes, atomic_write_json, sha256
from sabench.paths import BASELINE_MODELS
from sabench.provenance import git_info

#: Where models trained on demand go (relative to the working directory).
TRAINED_MODELS = Path("outputs") / "models"


def model_key(kind: str, spec: dict[str, Any]) -> str:
    """``<kind>-<12 hex>``: a hash of the kind and the canonical JSON of ``spec``."""
    blob = json.dumps({"kind": kind, "spec": spec}, sort_keys=True, default=str).encode()
    return f"{kind}-{hashlib.sha256(blob).hexdigest()[:12]}"


def search_dirs(extra: str | None = None) -> list[Path]:
    """Folders searched for a model, in order."""
    dirs = [Path(extra)] if extra else []
    return [*dirs, BASELINE_MODELS, TRAINED_MODELS]


def find(key: str, dirs: list[Path]) -> Path | None:
    """The first ``<dir>/<key>.pt`` that exists (with or without a sidecar), or None."""
    for d in dirs:
        if (d / f"{key}.pt").exists() or (d / f"{key}.json").exists():
            return d / f"{key}.pt"
    return None


def model_path(
    kind: str, spec: dict[str, Any], model_dir: str | None = None, out: Path | None = None
) -> Path:
    """Where the model of ``kind`` and ``spec`` is: ``<out>/<key>.pt`` when ``out`` is given (a
    training's folder), else the first of :func:`search_dirs` that has it, else where it would be
    trained on demand (:data:`TRAINED_MODELS`)."""
    key = model_key(kind, spec)
    if out is not None:
        return Path(out) / f"{key}.pt"
    found = find(key, search_dirs(model_dir))
    return found if found is not None else TRAINED_MODELS / f"{key}.pt"


def save(
    path: Path, state: dict[str, Any], kind: str, spec: dict[str, Any], extra: dict[str, Any]
) -> None:
    """Write weights then sidecar atomically (the sidecar, with the checksum, comes last)."""
    import torch

    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())
    sidecar = {
        "key": path.stem,
        "kind": kind,
        "spec": spec,
        "code": {
            "sabench": __version__,
            "torch": torch.__version__,
            "git": git_info(),
        },
        "sha256": sha256(path),
        **extra,
    }
    atomic_write_json(path.with_suffix(".json"), sidecar)


def load(path: Path, kind: str, spec: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The state dict and sidecar at ``path``, after every check.

    Raises:
        ModelError: if the sidecar is missing or unreadable, was made by another config, or the
            weights file is missing, changed since it was saved, or cannot be read.
    """
    import torch

    sidecar_path = path.with_suffix(".json")
    if not sidecar_path.exists():
        raise ModelError(f"{path}: no sidecar {sidecar_path.name}; retrain or restore it")
    try:
        sidecar = json.loads(sidecar_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f"{sidecar_path}: unreadable sidecar ({err}); delete both files") from None
    want = model_key(kind, spec)
    if (
        sidecar.get("key") != want
        or model_key(sidecar.get("kind", ""), sidecar.get("spec", {})) != want
    ):
        raise ModelError(
            f"{path}: the model was made by another config (sidecar key {sidecar.get('key')!r}, "
            f"this config asks for {want!r}); delete it or change the config back"
        )
    if not path.exists():
        raise ModelError(f"{path}: weights file missing next to its sidecar")
    if sha256(path) != sidecar.get("sha256"):
        raise ModelError(
            f"{path}: corrupted (its SHA-256 differs from the sidecar's); delete both files to "
            "retrain, or restore them"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ModelError(f"{path}: cannot be read by torch ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict):
        raise ModelError(f"{path}: not a state dict")
    return state, sidecar
