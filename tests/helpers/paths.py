"""Where the repository and the shared real recordings are (tests skip what is absent)."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
PIPER_DATASET = REPO_ROOT.parent / "shared" / "data" / "piper_pick_pen"
