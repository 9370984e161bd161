"""Reading the model file and checking its SHA-256 before anything runs it.

The bytes that are hashed are the bytes handed to onnxruntime, so a file
swapped between the check and the load cannot slip through.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from edge.files import write_bytes_atomic
from edge.segment.errors import SegmentError


def sha256_of_file(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_verified(path: str | Path, expected_sha256: str | None) -> tuple[bytes, str]:
    """The file's bytes and their SHA-256; SegmentError when missing or not the expected file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise SegmentError("model_missing", f"no model file at {p}") from None
    except OSError as exc:
        raise SegmentError("model_missing", f"cannot read model file {p}: {exc.strerror or exc}") from None
    digest = hashlib.sha256(data).hexdigest()
    if expected_sha256 is not None:
        want = expected_sha256.strip().lower()
        if len(want) != 64 or any(c not in "0123456789abcdef" for c in want):
            raise SegmentError("model_hash_mismatch", f"expected SHA-256 {expected_sha256!r} is not 64 hex digits")
        if digest != want:
            raise SegmentError(
                "model_hash_mismatch",
                f"{p} has SHA-256 {digest} ({len(data)} bytes), expected {want}: changed or truncated, refused",
            )
    return data, digest


def sidecar_path(model: str | Path) -> Path:
    """Where a model's expected SHA-256 lives: ``<model>.sha256`` beside it (``sha256sum`` format)."""
    p = Path(model)
    return p.with_name(p.name + ".sha256")


def write_sidecar(model: str | Path) -> str:
    """Hash the model file and write its sidecar; the digest."""
    digest = sha256_of_file(model)
    write_bytes_atomic(sidecar_path(model), f"{digest}  {Path(model).name}\n".encode())
    return digest


def not_a_model_file(model: str | Path) -> str | None:
    """Why nothing at ``model`` can be a model (a folder, nothing there), None when a file is there."""
    if Path(model).is_file():
        return None
    return "a folder, not a model file" if Path(model).is_dir() else "no model file there"


def read_sidecar(model: str | Path) -> str:
    """The SHA-256 recorded beside the model; SegmentError('model_hash_missing') when absent or not a hash,
    'model_missing' when the model itself is not there (a mistyped path is no missing hash file)."""
    what = not_a_model_file(model)
    if what:
        raise SegmentError("model_missing", f"{model}: {what}")
    side = sidecar_path(model)
    try:
        words = side.read_text(encoding="ascii").split()
    except (OSError, UnicodeDecodeError) as exc:
        why = "no such file" if isinstance(exc, FileNotFoundError) else str(exc)
        raise SegmentError("model_hash_missing", f"no expected SHA-256 for {model}: cannot read {side} ({why})") from None
    digest = words[0].lower() if words else ""
    if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise SegmentError("model_hash_missing", f"{side} does not start with a SHA-256 (64 hex digits)")
    return digest
