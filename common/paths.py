"""The repository's root folder: deploy/, schemas/, maps/, worlds/ and tests/data/ are under it."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
