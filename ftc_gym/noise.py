"""The noise streams: standard normals from generators seeded by ``np_random``.

The simulator needs 66 standard normals per robot per 10 ms control step (6 per 1 ms
truth step, 3 for the encoders, 3 for the camera; with ``Camera.dropout`` also one uniform
from the camera stream, after its normals, in each frame with a reading); the C core
draws them inside its step (``ftc_gym/_core/noise.h``, ``ziggurat.h``). This module
seeds the streams (:class:`NoiseStreams`) and holds the same generator and ziggurat in
plain Python: the readable statement of the algorithm and the reference the tests hold
the C one to (slow: tens of microseconds per normal).

Each robot has three independent streams (process, encoder, camera noise), so switching
one source off does not change the others. A stream is xoshiro256++ (Blackman & Vigna,
"Scrambled linear pseudorandom number generators", 2021; period 2^256 - 1) whose 256-bit
state is drawn from the env's ``np_random`` at reset (:meth:`NoiseStreams.reset_robot`):
a seed fixes every number. Normals come from a 256-layer ziggurat (Marsaglia & Tsang,
"The ziggurat method for generating random variables", 2000) with Marsaglia's exact
tail method beyond ``R``; one 64-bit draw gives the layer (8 bits), the sign (1 bit) and
a 52-bit uniform, so ~99 % of normals take one draw, a multiply and a compare.
"""

from __future__ import annotations

import math

import numpy as np

from ftc_gym import _ftc_core

__all__ = [
    "NoiseStreams",
    "STREAMS",
    "STREAM_PROCESS",
    "STREAM_ENCODER",
    "STREAM_CAMERA",
    "next_outputs",
    "fill_normals",
    "draw_normals",
    "ziggurat_tables",
]

STREAM_PROCESS, STREAM_ENCODER, STREAM_CAMERA = 0, 1, 2
STREAMS = 3
#: uint64 words of one robot's generator state: 4 per stream.
STATE_WORDS = 4 * STREAMS

_LAYERS = 256
#: Start of the tail (the rightmost layer boundary) and the area of each layer, for 256
#: layers under exp(-x^2 / 2) (Marsaglia & Tsang 2000).
ZIGGURAT_R = 3.6541528853610088
ZIGGURAT_V = 4.92867323399e-3
_U52 = float(2**52)


def ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ziggurat's layer boundaries and tables: ``(x, k, f)``.

    ``x[i]`` (257): the right edge of layer ``i`` (``x[0] = V / f(R)`` is the base layer's
    virtual width, tail included; ``x[1] = R``; ``x[256] = 0``), built from
    ``f(x[i+1]) = f(x[i]) + V / x[i]``; ``k[i] = x[i+1] / x[i] * 2^52``: a 52-bit uniform
    ``u`` below it gives ``u x[i] / 2^52`` under the curve for sure; ``f = exp(-x^2 / 2)``.
    """
    x = np.empty(_LAYERS + 1)
    x[1] = ZIGGURAT_R
    x[0] = ZIGGURAT_V / math.exp(-0.5 * ZIGGURAT_R**2)
    for i in range(1, _LAYERS - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(math.exp(-0.5 * x[i] ** 2) + ZIGGURAT_V / x[i]))
    x[_LAYERS] = 0.0
    f = np.exp(-0.5 * x**2)
    k = np.floor(x[1:] / x[:-1] * _U52)
    return x, k, f


_ZX, _ZKF, _ = ziggurat_tables()
# frozen into the kernels as constants: per-layer scale of the 52-bit uniform, thresholds
_ZW = _ZX[:-1] / _U52
_ZK = _ZKF.astype(np.int64)
# The curve values as frozen in ziggurat.h. numpy's exp rounds the last bit by the CPU's
# SIMD code path (13 of the 257 differ between AVX-512 and AVX2 machines), so the
# recomputed f is the recipe, within an ulp, and the frozen one is what both
# generators draw with.
_ZF = np.asarray(_ftc_core.ziggurat_tables()[3], dtype=np.float64)


# The kernels keep a stream's four state words in registers while they draw (a
# stream in memory would be reloaded after every store to the output: ~2x slower).
def _rotl(x: np.uint64, k: int) -> np.uint64:
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


def _next(s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64):  # noqa: ANN202
    """xoshiro256++: ``(output, s0, s1, s2, s3)`` -- the next 64-bit output and the state."""
    result = _rotl(s0 + s3, 23) + s0
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


_next_wrapping = _next


def _next(s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64):  # noqa: ANN202
    """As above, with numpy's uint64 wrap-around (the generator's arithmetic) silenced."""
    with np.errstate(over="ignore"):
        return _next_wrapping(s0, s1, s2, s3)


def _unit(r: np.uint64) -> float:
    """A 64-bit output as a uniform double in [0, 1) (its top 53 bits)."""
    return float(np.int64(r >> np.uint64(11))) * (1.0 / 9007199254740992.0)


def _normal(s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64):  # noqa: ANN202
    """``(z, s0, s1, s2, s3)``: one standard normal by the ziggurat (see the module)."""
    while True:
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        i = np.int64(r & np.uint64(0xFF))
        neg = (r >> np.uint64(8)) & np.uint64(1)
        u = np.int64(r >> np.uint64(12))  # 52 bits
        x = float(u) * _ZW[i]
        if u < _ZK[i]:
            return (-x if neg else x), s0, s1, s2, s3
        if i == 0:  # the tail beyond R (Marsaglia 1964): exact
            while True:
                r1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                r2, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                xx = -math.log1p(-_unit(r1)) / ZIGGURAT_R
                yy = -math.log1p(-_unit(r2))
                if yy + yy > xx * xx:
                    t = ZIGGURAT_R + xx
                    return (-t if neg else t), s0, s1, s2, s3
        # the wedge of layer i: a uniform height between f(x[i]) and f(x[i+1])
        r1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        y = _ZF[i] + _unit(r1) * (_ZF[i + 1] - _ZF[i])
        if y < math.exp(-0.5 * x * x):
            return (-x if neg else x), s0, s1, s2, s3


def _load(st: np.ndarray, o: int):  # noqa: ANN202
    """A stream's four state words ``st[o : o + 4]``, into registers."""
    return st[o], st[o + 1], st[o + 2], st[o + 3]


def _store(
    st: np.ndarray, o: int, s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64
) -> None:
    """Write a stream's state back to ``st[o : o + 4]``."""
    st[o] = s0
    st[o + 1] = s1
    st[o + 2] = s2
    st[o + 3] = s3


def fill_normals(st: np.ndarray, o: int, out: np.ndarray, oo: int, n: int) -> None:
    """``out[oo : oo + n]`` <- ``n`` standard normals from the xoshiro256++ stream whose
    state is ``st[o : o + 4]`` (uint64), advancing it."""
    s0, s1, s2, s3 = _load(st, o)
    for j in range(n):
        z, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
        out[oo + j] = z
    _store(st, o, s0, s1, s2, s3)


def next_outputs(st: np.ndarray, o: int, n: int) -> np.ndarray:
    """The next ``n`` raw 64-bit outputs of the stream at ``st[o : o + 4]`` (advances it)."""
    out = np.empty(n, dtype=np.uint64)
    s0, s1, s2, s3 = _load(st, o)
    for j in range(n):
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        out[j] = r
    _store(st, o, s0, s1, s2, s3)
    return out


def draw_normals(st: np.ndarray, o: int, n: int) -> np.ndarray:
    """``n`` standard normals from the stream at ``st[o : o + 4]`` (advances it); for tests
    and offline use."""
    out = np.empty(n)
    fill_normals(st, o, out, 0, n)
    return out


_ZERO_STATE = bytes(32)


class NoiseStreams:
    """The generator states of N robots: ``state[i]`` holds robot ``i``'s three streams
    (:data:`STREAM_PROCESS`, :data:`STREAM_ENCODER`, :data:`STREAM_CAMERA`, 4 uint64 words
    each), advanced in place by the kernels that draw from them."""

    def __init__(self, n: int) -> None:
        self.state = np.zeros((n, STATE_WORDS), dtype=np.uint64)

    def reset_robot(self, i: int, rng: np.random.Generator) -> None:
        """Draw robot ``i``'s three stream states from ``rng`` (the env's ``np_random``).

        The words are ``rng``'s next 12 raw 64-bit outputs (the same numbers, and the same
        advance of ``rng``, as ``rng.integers(0, 2**64, 12, dtype=np.uint64)``, ~10x
        cheaper)."""
        s = rng.bit_generator.random_raw(STATE_WORDS)
        raw = s.tobytes()
        for j in range(STREAMS):  # xoshiro's one forbidden state (p = 2^-256)
            if raw[32 * j : 32 * j + 32] == _ZERO_STATE:
                s[4 * j] = 1
        self.state[i] = s
