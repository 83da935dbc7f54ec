"""Per-tick records of a run in numpy columns: the scorers' and the logs' storage.

Each column is allocated for the run's tick budget up front, so a tick only copies its values
into the next row: no Python object per tick, nothing for the garbage collector to walk while
the loop runs. A run longer than its estimate grows every column by another block.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["TickRecords"]

#: Rows added when a run outgrows its columns.
_BLOCK = 4096


class TickRecords:
    """Rows of named columns. ``columns`` maps each name to (shape of one row's value, dtype);
    ``capacity``: the rows allocated at first (the run's tick budget).

    >>> r = TickRecords({"t": ((), float), "q": ((2,), float)}, capacity=2)
    >>> r.append(t=0.0, q=(1.0, 2.0)); r.append(t=0.001, q=(3.0, 4.0)); len(r)
    2
    >>> r["q"][-1].tolist()
    [3.0, 4.0]
    """

    def __init__(
        self, columns: Mapping[str, tuple[tuple[int, ...], DTypeLike]], capacity: int = _BLOCK
    ) -> None:
        self._rows = max(1, int(capacity))
        self._data = {
            name: np.zeros((self._rows, *shape), dtype=dtype)
            for name, (shape, dtype) in columns.items()
        }
        self.n = 0

    def append(self, **row: Any) -> None:
        """Write the next row: one value per column (missing columns keep zeros)."""
        k = self.n
        if k == self._rows:
            self._rows += _BLOCK
            for name, column in self._data.items():
                grown = np.zeros((self._rows, *column.shape[1:]), dtype=column.dtype)
                grown[:k] = column
                self._data[name] = grown
        data = self._data
        for name, value in row.items():
            data[name][k] = value
        self.n = k + 1

    def amend(self, **row: Any) -> None:
        """Write values into the last row (what a tick learns after the plant's step)."""
        k = self.n - 1
        for name, value in row.items():
            self._data[name][k] = value

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, name: str) -> np.ndarray:
        """The column's rows so far (a view)."""
        return self._data[name][: self.n]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column's rows so far (views)."""
        return {name: column[: self.n] for name, column in self._data.items()}
