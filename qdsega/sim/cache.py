"""The transition cache: each distinct simulated transition once, in flat arrays for numba.

Why transitions can be cached at all is in ``DESIGN.md``: the upper agent waits until every
lower agent has arrived, so a transition's outcome depends on (from-state, to-state) only.
For the legged robot that also needs a floor that is the same in every direction: every
step is simulated heading +x, a walk meets it at any heading, and MuJoCo's default
pyramidal friction cone is not (the model uses the elliptic one; tested). A transition is
keyed by both states' symbols, a byte each (``transition_key``) and stored as one row of
fixed-size *fields* (e.g. the lower agents' reason) and, optionally, a variable number of
*samples* (e.g. the joint angles along the motion) appended to one pool; a row with samples
also gets the fields ``start`` and ``length`` into the pool. Arrays grow by doubling and
``columns`` hands out views, so adding costs no copy of what is stored. What is cached
never changes a result: a transition's simulation does not depend on its batch (tested), so
an empty cache after a resume gives the same run, and ``keep`` may drop what is no longer
needed to bound the memory (``epoch`` counts drops: rows handed out before one are void).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

#: a column's (dtype, shape of one entry)
ColumnSpec = tuple[Any, tuple[int, ...]]


def transition_key(before: np.ndarray, after: np.ndarray | None = None) -> bytes:
    """The cache key of the transition ``before -> after`` (or of the state ``before``): the
    two states' keys (``state_key``) one after the other."""
    key = state_key(before)
    return key if after is None else key + state_key(after)


#: the first byte of a state key whose values do not all lie in 0-127: no byte of a small
#: key is 0x80 or more, so a key of two states splits one way only
_WIDE = b"\xff"


def state_key(state: np.ndarray) -> bytes:
    """The bytes that name a state of integer symbols, whatever its dtype: one byte a value
    where every value lies in 0-127 (the robots' symbols: leg states 1-4, gene indices),
    else ``0xff`` and eight bytes a value. A dict of 24-byte keys holds a cached step in
    about 150 bytes, of 192-byte ones (eight bytes a value) in about 520: 310 MB less for
    the 830 k steps of a legged physics run's intact phase (``centred``)."""
    values = np.ascontiguousarray(state, np.int64)
    symbols = values.ravel().tolist()
    if symbols and min(symbols) >= 0 and max(symbols) <= 127:
        return bytes(symbols)
    return _WIDE + values.tobytes()


def state_keys(states: np.ndarray) -> list[bytes]:
    """``state_key`` of each row of ``states`` ``(n, ...)``, at numpy's speed."""
    values = np.ascontiguousarray(states, np.int64)
    if values.size and values.min() >= 0 and values.max() <= 127:
        return [row.tobytes() for row in values.astype(np.uint8)]
    return [state_key(row) for row in values]


def _grown(array: np.ndarray, needed: int) -> np.ndarray:
    if needed <= array.shape[0]:
        return array
    size = array.shape[0]
    while size < needed:
        size *= 2
    out = np.zeros((size, *array.shape[1:]), dtype=array.dtype)
    out[: array.shape[0]] = array
    return out


class TransitionCache:
    """Simulated transitions: ``index`` (key -> row), fields per row, pooled samples."""

    def __init__(self, fields: Mapping[str, ColumnSpec],
                 samples: Mapping[str, ColumnSpec] | None = None) -> None:
        self.index: dict[bytes, int] = {}
        self.epoch = 0  # times ``keep`` dropped rows: rows of an older epoch are void
        self.n = 0  # transitions stored
        self.n_samples = 0  # samples stored
        specs = dict(fields)
        if samples:
            specs.update(start=(np.int64, ()), length=(np.int64, ()))
        self._fields = {k: np.zeros((1024, *shape), dtype) for k, (dtype, shape) in specs.items()}
        self._samples = {k: np.zeros((1 << 16, *shape), dtype)
                         for k, (dtype, shape) in (samples or {}).items()}

    def __len__(self) -> int:
        return self.n

    def add(self, key: bytes, record: Mapping[str, Any],
            samples: Mapping[str, np.ndarray] | None = None) -> int:
        """Store one transition; returns its row."""
        row = self.n
        for name in self._fields:
            self._fields[name] = _grown(self._fields[name], row + 1)
        if self._samples:
            k = len(next(iter(samples.values())))
            for name, values in samples.items():
                self._samples[name] = _grown(self._samples[name], self.n_samples + k)
                self._samples[name][self.n_samples:self.n_samples + k] = values
            record = {**record, "start": self.n_samples, "length": k}
            self.n_samples += k
        for name, value in record.items():
            self._fields[name][row] = value
        self.index[key] = row
        self.n += 1
        return row

    def keep(self, keys: Iterable[bytes]) -> int:
        """Drop every stored transition but those of ``keys`` (keys not stored are
        ignored); the kept ones are renumbered in their order and their samples compacted
        into new arrays (views handed out before stay valid, of the old ones). Returns how
        many were dropped; if any, ``epoch`` goes up by one."""
        rows = np.array(sorted({self.index[k] for k in keys if k in self.index}),
                        dtype=np.int64)
        dropped = self.n - len(rows)
        if dropped == 0:
            return 0
        size = max(1024, 1 << int(len(rows)).bit_length())
        fields = {}
        for name, values in self._fields.items():
            fields[name] = np.zeros((size, *values.shape[1:]), dtype=values.dtype)
            fields[name][:len(rows)] = values[rows]
        if self._samples:
            start, length = self._fields["start"][rows], self._fields["length"][rows]
            n_samples = int(length.sum())
            offsets = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
            take = np.repeat(start - offsets, length) + np.arange(n_samples)
            pool = max(1 << 16, 1 << n_samples.bit_length())
            for name, values in self._samples.items():
                self._samples[name] = np.zeros((pool, *values.shape[1:]), dtype=values.dtype)
                self._samples[name][:n_samples] = values[take]
            fields["start"][:len(rows)] = offsets
            self.n_samples = n_samples
        self._fields = fields
        renumber = {int(old): new for new, old in enumerate(rows)}
        self.index = {k: renumber[r] for k, r in self.index.items() if r in renumber}
        self.n = len(rows)
        self.epoch += 1
        return dropped

    def columns(self) -> dict[str, np.ndarray]:
        """Views of every field ``(n, ...)`` and every sample pool ``(n_samples, ...)``."""
        out = {k: v[: self.n] for k, v in self._fields.items()}
        out.update({k: v[: self.n_samples] for k, v in self._samples.items()})
        return out

    def samples(self, row: int) -> dict[str, np.ndarray]:
        """Copies of the samples of one stored transition."""
        a, n = int(self._fields["start"][row]), int(self._fields["length"][row])
        return {k: v[a:a + n].copy() for k, v in self._samples.items()}
