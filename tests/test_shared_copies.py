"""The repository's copies of the spec and its samples (docs/spec/, docs/samples/) against ../shared.

The contracts live in ../shared beside the checkout where the project is developed; the repository ships
copies so that a clone stands alone. Where ../shared exists, every file there must be in the copy, byte for
byte, and the copy must hold nothing else: a spec or sample that moved on fails here, by name.
"""

from __future__ import annotations

from pathlib import Path

from edge.bundle import SPEC_SAMPLES_DIR

from .conftest import REPO

SHARED = REPO.parent / "shared"
SPEC_DIR = REPO / "docs" / "spec"


def _files(root: Path, pattern: str) -> dict[str, Path]:
    """Files under root's entries matching pattern, by path relative to root."""
    out = {}
    for top in root.glob(pattern):
        for p in [top] if top.is_file() else top.rglob("*"):
            if p.is_file():
                out[p.relative_to(root).as_posix()] = p
    return out


def differences(shared: Path, spec_copy: Path, samples_copy: Path) -> list[str]:
    """One line per file where the copies and ../shared disagree."""
    found = []
    for name, sub, copy, pattern in (("spec", "spec", spec_copy, "*.md"),
                                     ("samples", "samples", samples_copy, "sample_*")):
        theirs, ours = _files(shared / sub, pattern), _files(copy, pattern)
        for rel in sorted(theirs.keys() | ours.keys()):
            if rel not in ours:
                found.append(f"{name}/{rel}: in ../shared, missing from the copy")
            elif rel not in theirs:
                found.append(f"{name}/{rel}: in the copy, gone from ../shared")
            elif theirs[rel].read_bytes() != ours[rel].read_bytes():
                found.append(f"{name}/{rel}: differs from ../shared/{sub}/{rel}")
    return found


def test_copies_match_shared():
    """Byte for byte against ../shared where it exists. A clone with nothing beside it (as anyone who clones
    the repository from a public host gets it) has nothing to compare with: there the test checks only that
    the copies are there and passes, not skips, since under CI=true no skip is allowed."""
    required = ["CUTTING.md", "BUNDLE.md"]
    assert [n for n in required if not (SPEC_DIR / n).is_file()] == []
    bundles = sorted(p.name for p in SPEC_SAMPLES_DIR.glob("sample_*"))
    assert bundles == ["sample_1", "sample_2", "sample_3"]
    for b in bundles:
        for f in ("camera.json", "color.png", "depth.png", "expected.json", "handeye.json",
                  "truth/body.png", "truth/ribs.png", "truth/spine.png"):
            assert (SPEC_SAMPLES_DIR / b / f).is_file(), f"{b}/{f}"
    if SHARED.is_dir():
        assert differences(SHARED, SPEC_DIR, SPEC_SAMPLES_DIR) == []


def test_a_file_that_moved_on_is_named(tmp_path):
    shared, repo = tmp_path / "shared", tmp_path / "repo"
    for root in (shared, repo / "docs"):
        (root / "spec").mkdir(parents=True)
        (root / "spec" / "CUTTING.md").write_bytes(b"v2\n")
        (root / "samples" / "sample_1" / "truth").mkdir(parents=True)
        (root / "samples" / "sample_1" / "truth" / "ribs.png").write_bytes(b"\x89PNG ribs")
    (repo / "docs" / "samples" / "README.md").write_text("ours: where they came from, not a sample")
    spec, samples = repo / "docs" / "spec", repo / "docs" / "samples"
    assert differences(shared, spec, samples) == []

    (shared / "spec" / "CUTTING.md").write_bytes(b"v3\n")
    (shared / "samples" / "sample_1" / "truth" / "ribs.png").write_bytes(b"\x89PNG ribs, redrawn")
    (shared / "samples" / "sample_2").mkdir()
    (shared / "samples" / "sample_2" / "color.png").write_bytes(b"\x89PNG")
    (samples / "sample_1" / "stale.json").write_text("{}")
    assert differences(shared, spec, samples) == [
        "spec/CUTTING.md: differs from ../shared/spec/CUTTING.md",
        "samples/sample_1/stale.json: in the copy, gone from ../shared",
        "samples/sample_1/truth/ribs.png: differs from ../shared/samples/sample_1/truth/ribs.png",
        "samples/sample_2/color.png: in ../shared, missing from the copy",
    ]
