"""The stored learning filters (L, Q per joint and feedback law): rrr_ilc's packaged
config/ilc_filters.yaml, written by rrr-ilc-design --write-config (docs/frf.md). ROS-free."""
from __future__ import annotations

from pathlib import Path

import yaml

from rrr_common.paths import config_path
from rrr_ilc.qdesign import QFilter
from rrr_ilc.zpetc import Zpetc, l_from_dict


def packaged_path() -> Path:
    return config_path("rrr_ilc", "ilc_filters.yaml", must_exist=False)


def load_filters(feedback: str, path: Path | None = None) -> dict[int, tuple["Zpetc", QFilter]]:
    """The packaged (or ``path``'s) L and Q per joint (1-based) of ``feedback``; ValueError
    naming the file and the key if absent or malformed."""
    path = Path(path) if path else packaged_path()
    try:
        doc = yaml.safe_load(path.read_text())
        d = doc["designs"][feedback]["joints"]
    except (OSError, KeyError, TypeError, yaml.YAMLError) as ex:
        raise ValueError(f"{path}: no learning filters for feedback {feedback!r} ({ex}); run "
                         f"rrr-ilc-design --measure --feedback {feedback} --write-config") from None
    return {int(j): (l_from_dict(v["L"], f"{path}: joint {j} L"),
                     QFilter.from_dict(v["Q"], f"{path}: joint {j} Q")) for j, v in d.items()}
