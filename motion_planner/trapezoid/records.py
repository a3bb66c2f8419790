"""Structs of arrays, one row per move or block, that slice and concatenate as a whole."""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Records:
    """Base for dataclasses whose array fields all have one row per item.

    Non-array fields (flags) are taken from the last record on concatenation: the latest state."""

    def __len__(self) -> int:
        return len(self._arrays()[0][1])

    def _arrays(self) -> list[tuple[str, np.ndarray]]:
        return [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)]

    def slice(self, begin: int, stop: int | None = None):
        return dataclasses.replace(self, **{name: a[begin:stop] for name, a in self._arrays()})

    @classmethod
    def concatenate(cls, parts: list):
        if len(parts) == 1:
            return parts[0]
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name, _ in parts[0]._arrays()}
        return dataclasses.replace(parts[-1], **arrays)
