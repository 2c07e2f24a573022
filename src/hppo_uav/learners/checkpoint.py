"""Checkpoints and policy files: safetensors for the tensors, JSON for everything else; never pickle.

A file pair ``NAME.safetensors`` + ``NAME.json``. The JSON is written last and records the size and
SHA-256 of the tensor file, so a half-written, corrupt or mismatched pair is detected and refused
with a one-line :class:`~hppo_uav.errors.UserError`.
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

FORMAT = "hppo-uav/1"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_pair(base: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """Write ``base.safetensors`` then ``base.json`` atomically (temporary files, then rename)."""
    base = Path(base)
    base.parent.mkdir(parents=True, exist_ok=True)
    st, js = base.with_suffix(".safetensors"), base.with_suffix(".json")
    tmp_st, tmp_js = st.with_name(st.name + ".tmp"), js.with_name(js.name + ".tmp")
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp_st))
    meta = dict(meta, format=FORMAT, tensors_sha256=_sha256(tmp_st), tensors_bytes=tmp_st.stat().st_size)
    tmp_js.write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    os.replace(tmp_st, st)
    os.replace(tmp_js, js)


def load_pair(base: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a pair written by :func:`save_pair`; refuse anything missing, corrupt or mismatched."""
    base = Path(base)
    st, js = base.with_suffix(".safetensors"), base.with_suffix(".json")
    for path in (js, st):
        if not path.is_file():
            raise UserError(f"{path}: no such file (a checkpoint is a .safetensors and .json pair)")
    try:
        meta = json.loads(js.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{js}: not valid JSON ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise UserError(f"{js}: not an hppo-uav checkpoint (format {found!r}, expected {FORMAT!r})")
    if st.stat().st_size != meta.get("tensors_bytes") or _sha256(st) != meta.get("tensors_sha256"):
        raise UserError(f"{st}: does not match {js.name} (size or SHA-256 differs): corrupt or from another run")
    try:
        tensors = load_file(str(st))
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserError(f"{st}: unreadable safetensors file ({exc})") from None
    return tensors, meta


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
