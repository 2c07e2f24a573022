"""Checkpoints and policy files: safetensors for the tensors, JSON for everything else; never pickle.

A file pair ``NAME.safetensors`` + ``NAME.json``. The JSON is written last and records the size and
SHA-256 of the tensor file, so a half-written, corrupt or mismatched pair is detected and refused
with a one-line :class:`~hppo_uav.errors.UserError`; :func:`check_shapes` checks the other half,
the JSON's settings against the tensors' shapes.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from hppo_uav.errors import UserError
from hppo_uav.files import atomic_path, write_atomic

FORMAT = "hppo-uav/1"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _pending(js: Path) -> Path:
    return js.with_name(js.name + ".pending")


def save_pair(base: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """Write ``base.safetensors`` and ``base.json`` so that a kill at any moment leaves a whole pair,
    the old one or the new one: the tensors go to a temporary file, the new JSON to
    ``base.json.pending``, then the tensors and the JSON are renamed into place, in that order.
    Between the two renames the pending JSON describes the tensor file, and :func:`load_pair` reads it."""
    base = Path(base)
    st, js = base.with_suffix(".safetensors"), base.with_suffix(".json")
    try:
        with atomic_path(st) as tmp_st:
            save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp_st))
            meta = dict(meta, format=FORMAT, tensors_sha256=_sha256(tmp_st), tensors_bytes=tmp_st.stat().st_size)
            write_atomic(_pending(js), json.dumps(meta, indent=1, sort_keys=True) + "\n")
        os.replace(_pending(js), js)
    except OSError as exc:  # named as the pair's file the user knows, not the pending one
        name = str(js) if str(exc.filename or "").endswith(".pending") or exc.filename is None else exc.filename
        raise OSError(exc.errno, exc.strerror, name) from None


def _read_meta(js: Path) -> dict[str, Any]:
    try:
        meta = json.loads(js.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{js}: not valid JSON ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise UserError(f"{js}: not an hppo-uav checkpoint (format {found!r}, expected {FORMAT!r})")
    return meta


def _matches(st: Path, meta: dict[str, Any]) -> bool:
    return st.stat().st_size == meta.get("tensors_bytes") and _sha256(st) == meta.get("tensors_sha256")


def load_pair(base: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a pair written by :func:`save_pair`; refuse anything missing, corrupt or mismatched."""
    base = Path(base)
    st, js = base.with_suffix(".safetensors"), base.with_suffix(".json")
    for path in (js, st):
        if not path.is_file():
            raise UserError(f"{path}: no such file (a checkpoint is a .safetensors and .json pair)")
    meta = _read_meta(js)
    if not _matches(st, meta):
        pending = _pending(js)
        try:  # a writer killed between its two renames: the pending JSON describes the new tensors
            meta = _read_meta(pending) if pending.is_file() else None
        except UserError:
            meta = None
        if meta is None or not _matches(st, meta):
            raise UserError(f"{st}: does not match {js.name} (size or SHA-256 differs): corrupt or from another run")
    try:
        tensors = load_file(str(st))
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserError(f"{st}: unreadable safetensors file ({exc})") from None
    return tensors, meta


def check_shapes(tensors: dict[str, torch.Tensor], expected: dict[str, tuple[int, ...]], where: str,
                 settings: str) -> None:
    """Refuse a pair whose tensors do not have the shapes its JSON's settings imply: one line naming
    the first tensor that is missing, extra or of another shape, and the settings that imply it."""
    for name, shape in expected.items():
        if name not in tensors:
            raise UserError(f"{where}: the JSON's settings ({settings}) need tensor {name!r}, which the "
                            ".safetensors file lacks: the two halves of the pair do not match")
        found = tuple(tensors[name].shape)
        if found != tuple(shape):
            raise UserError(f"{where}: the JSON's settings ({settings}) give {name} the shape {tuple(shape)}, "
                            f"the .safetensors file holds {found}: the two halves of the pair do not match")


def resolve_policy_path(source: str | Path) -> Path:
    """A run folder (its final policy, else its latest checkpoint) or a file of a pair -> pair base."""
    path = Path(source)
    if path.is_dir():
        for name in ("policy", "checkpoint"):
            if (path / f"{name}.json").is_file():
                return path / name
        raise UserError(f"{path}: no policy.json or checkpoint.json in this folder")
    if path.suffix in (".json", ".safetensors"):
        return path.with_suffix("")
    if path.with_suffix(".json").is_file():
        return path
    raise UserError(f"{path}: no such run folder or checkpoint")
