"""Reading the model file and checking its SHA-256 before anything runs it.

The bytes that are hashed are the bytes handed to onnxruntime, so a file
swapped between the check and the load cannot slip through.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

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
