"""Where the repository and its fixed files are (one place, so no module counts parents)."""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
DBC_PATH = REPO_ROOT / "firmware" / "proto" / "cpgwalk.dbc"
NAO_REFERENCE = REPO_ROOT / "sim" / "reference" / "nao_model.json"
