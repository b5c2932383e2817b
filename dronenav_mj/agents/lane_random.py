"""Bounded integers of K numpy Generators drawn together, each lane's stream exactly its own.

`Generator.integers(0, n, size)` (n ≤ 2³²) maps 32-bit draws to [0, n) by Lemire's rejection
method, and PCG64 deals the 32-bit draws from 64-bit words: the low half of a fresh word, then
its high half (kept in the bit generator for the next call). LaneIntegers draws the words with
`random_raw`, keeps that spare half per lane itself and applies the same rejection rule to all
lanes in numpy, so one call costs one `random_raw` per lane instead of one `integers`. The
generators must then not draw bounded integers elsewhere (their doubles, from whole words, are
unaffected); a test checks the streams against Generator.integers, rejections included.
"""

from __future__ import annotations

import numpy as np

_LOW = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)


class LaneIntegers:
    """Generator.integers of K PCG64 generators, lane by lane bit-identical to numpy's."""

    def __init__(self, rngs: list[np.random.Generator]) -> None:
        self.bitgens = [r.bit_generator for r in rngs]
        if not all(isinstance(b, np.random.PCG64) for b in self.bitgens):
            raise TypeError("LaneIntegers needs PCG64 generators (np.random.default_rng)")
        states = [b.state for b in self.bitgens]
        self.has_half = np.array([bool(s["has_uint32"]) for s in states])
        """Whether lane j holds the high half of its last word (PCG64's has_uint32)."""
        self.half = np.array([s["uinteger"] for s in states], dtype=np.uint64)
        """That high half (PCG64's uinteger)."""
        for b in self.bitgens:  # the spare halves live here from now on
            s = b.state
            s["has_uint32"], s["uinteger"] = 0, 0
            b.state = s

    def keep(self, lanes: np.ndarray) -> None:
        """Go on with only `lanes` (indices into the current lanes, in order)."""
        self.bitgens = [self.bitgens[j] for j in lanes]
        self.has_half = self.has_half[lanes]
        self.half = self.half[lanes]

    def part(self, lanes: slice) -> LaneIntegers:
        """The draws of a contiguous range of lanes, sharing their state with this object."""
        sub = LaneIntegers.__new__(LaneIntegers)
        sub.bitgens = self.bitgens[lanes]
        sub.has_half, sub.half = self.has_half[lanes], self.half[lanes]  # views
        return sub

    def one(self, j: int, n: int) -> int:
        """Lane j's `integers(n)`."""
        threshold = (2**32 - n) % n
        while True:
            if self.has_half[j]:
                u = int(self.half[j])
                self.has_half[j] = False
            else:
                word = int(self.bitgens[j].random_raw())
                u = word & 0xFFFFFFFF
                self.half[j] = word >> 32
                self.has_half[j] = True
            m = u * n
            if m & 0xFFFFFFFF >= threshold:
                return m >> 32

    def below(self, n: int | np.ndarray, count: int) -> np.ndarray:
        """(K, count) int64: row j is lane j's `integers(0, n_j, size=count)` (n: one bound
        for all lanes or one per lane)."""
        k = len(self.bitgens)
        if np.ndim(n) == 0 and 1 < n < 2**32 and count % 2 == 0 and count and k:
            return self._below_even(int(n), count)
        bound = np.broadcast_to(np.asarray(n, dtype=np.int64), (k,))
        if (bound < 1).any() or (bound >= 2**32).any():
            raise ValueError(f"LaneIntegers draws below n in [1, 2**32), got {n}")
        has = self.has_half
        drawing = bound > 1  # numpy draws nothing for integers(0, 1)
        words = np.where(drawing, -(-(count - has.astype(np.int64)) // 2), 0)
        if count == 0 or not drawing.any():
            return np.zeros((k, count), dtype=np.int64)
        width = int(words.max())
        raw = np.zeros((k, width), dtype=np.uint64)
        for j, (b, w) in enumerate(zip(self.bitgens, words)):
            if w:
                raw[j, :w] = b.random_raw(int(w))
        halves = np.empty((k, 1 + 2 * width), dtype=np.uint64)
        halves[:, 0] = self.half
        halves[:, 1::2] = raw & _LOW
        halves[:, 2::2] = raw >> _SHIFT
        first = np.where(has, 0, 1)
        if has.all() or not has.any():
            u = halves[:, int(first[0]) : int(first[0]) + count]
        else:
            at = np.minimum(first[:, None] + np.arange(count), 2 * width)
            u = np.take_along_axis(halves, at, axis=1)
        m = u * bound.astype(np.uint64)[:, None]
        threshold = ((2**32 - bound) % bound).astype(np.uint64)
        out = (m >> _SHIFT).astype(np.int64)
        out[~drawing] = 0
        used = first + count  # halves[:, :used] consumed; one more is the spare, if drawn
        spare = np.where(drawing, used < 1 + 2 * words, has)
        taken = halves[np.arange(k), np.minimum(used, 2 * width)]
        self.half[:] = np.where(drawing, np.where(spare, taken, 0), self.half)
        self.has_half[:] = spare
        rejected = drawing & ((m & _LOW) < threshold[:, None]).any(axis=1)
        for j in np.flatnonzero(rejected):
            stream = halves[j, first[j] : 1 + 2 * int(words[j])]
            out[j] = self._redraw(j, int(bound[j]), stream, count)
        return out

    def _below_even(self, n: int, count: int) -> np.ndarray:
        """below() for one bound and an even count (the replay's draws): every lane takes
        count / 2 whole words, and a lane holding a spare half starts with it and keeps the
        high half of its last word as the new spare."""
        has = self.has_half
        width = count // 2
        raw = np.empty((len(self.bitgens), width), dtype=np.uint64)
        for j, b in enumerate(self.bitgens):
            raw[j] = b.random_raw(width)
        halves = raw.view(np.uint32)  # little-endian: low, high, low, high, ...
        u = halves
        old = self.half.copy()
        if has.any():
            u = halves.copy()
            u[has, 1:] = halves[has, :-1]
            u[has, 0] = old[has]
            self.half[has] = halves[has, -1]
        out = ((u.astype(np.uint64) * np.uint64(n)) >> _SHIFT).astype(np.int64)
        threshold = (2**32 - n) % n
        if threshold:
            for j in np.flatnonzero((u * np.uint32(n) < threshold).any(axis=1)):
                stream = np.concatenate([old[j : j + 1], halves[j]]) if has[j] else halves[j]
                out[j] = self._redraw(int(j), n, stream, count)
        return out

    def _redraw(self, j: int, n: int, stream: np.ndarray, count: int) -> np.ndarray:
        """Lane j's draw one value at a time (a rejection shifts the rest of its stream)."""
        threshold = (2**32 - n) % n
        values = [int(v) for v in stream]
        pos = 0
        out = np.empty(count, dtype=np.int64)
        for i in range(count):
            while True:
                if pos == len(values):
                    word = int(self.bitgens[j].random_raw())
                    values += [word & 0xFFFFFFFF, word >> 32]
                m = values[pos] * n
                pos += 1
                if m & 0xFFFFFFFF >= threshold:
                    out[i] = m >> 32
                    break
        self.has_half[j] = pos < len(values)
        self.half[j] = values[pos] if pos < len(values) else 0
        return out
