# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False
"""The thin binding of the C core (``core.h``, declared for Cython in ``ftc_core.pxd``).

Four jobs, in this order: the struct layouts and the return schema's table as the
compiler reports them (:func:`layout`, :func:`output_table`); the argument checks, one
helper per check; the handles that hold checked arrays and step them with one C call
(:class:`Batch`: the simulation, :class:`Filter`: the paper's EKF, :class:`Assessor`:
scoring and features, :class:`Pipeline`: the three in one pass, :class:`Pursuit`); and
the envs' return values, built from the schema (:class:`Outputs`, :class:`Stepper`).

What the C core refuses comes back as an exception: a non-finite action as
:class:`~ftc_gym.errors.NonFiniteAction` (a ``ValueError``), a step that needs a reset
as :class:`~ftc_gym.errors.ResetNeeded`, an estimate that became non-finite as
:class:`~ftc_gym.estimation.base.NonFiniteEstimate`. Units are the paper's: inches,
radians, seconds, rad/s.
"""

from cpython.object cimport PyTypeObject
from cpython.pycapsule cimport PyCapsule_GetPointer
from cpython.ref cimport Py_INCREF
from libc.stdint cimport int64_t, uint8_t, uint64_t, uintptr_t
from libc.string cimport memcpy, memset
from numpy.random cimport bitgen_t

from ftc_core cimport *

import numpy as np

cimport numpy as cnp

from ftc_gym.errors import NonFiniteAction, ResetNeeded
from ftc_gym.estimation.base import NonFiniteEstimate

cdef extern from "Python.h":
    # a dict with room for minused entries (no resizing while an info is filled)
    dict _PyDict_NewPresized(Py_ssize_t minused)

cdef extern from "numpy/arrayobject.h":
    # (steals a reference to descr)
    object PyArray_NewFromDescr(PyTypeObject *subtype, cnp.dtype descr, int nd,
                                cnp.npy_intp *dims, cnp.npy_intp *strides, void *data,
                                int flags, object obj)

cnp.import_array()

# --- layouts -------------------------------------------------------------------------------

def layout():
    """``{struct name: (sizeof, [(field, offset, size, kind, shape), ...])}`` as compiled.

    ``kind`` is ``"f"`` (double), ``"i"`` (int64) or ``"u"`` (uint64); ``shape`` is
    ``()`` for a scalar field, else the C array's dimensions."""
    out = {}
    cdef int k = 0
    while ftc_types[k].type_name != NULL:
        out[ftc_types[k].type_name.decode()] = (ftc_types[k].size, [])
        k += 1
    k = 0
    while ftc_fields[k].type_name != NULL:
        f = ftc_fields[k]
        shape = tuple(int(d) for d in f.shape[:2] if d > 0)
        out[f.type_name.decode()][1].append(
            (f.name.decode(), f.offset, f.size, chr(f.kind), shape))
        k += 1
    return out


def _dtype(size, fields):
    kinds = {"f": np.float64, "i": np.int64, "u": np.uint64}
    return np.dtype({
        "names": [f[0] for f in fields],
        "formats": [(kinds[f[3]], f[4]) if f[4] else kinds[f[3]] for f in fields],
        "offsets": [f[1] for f in fields],
        "itemsize": size,
    })


#: The structured dtype of each struct of ``core.h``, by its C name.
DTYPES = {name: _dtype(size, fields) for name, (size, fields) in layout().items()}


def output_table():
    """The return schema (``ftc_output_table``): ``(name, group, kind, width)`` of every
    output in ``enum ftc_output``'s order; ``group`` is ``enum ftc_output_group``,
    ``kind`` ``"f"`` (float64), ``"i"`` (int64), ``"b"`` (bool) or ``"g"`` (float32)."""
    cdef int k
    return [(ftc_output_table[k].name.decode(), ftc_output_table[k].group,
             chr(ftc_output_table[k].kind), ftc_output_table[k].width)
            for k in range(FTC_OUTPUTS)]


def ziggurat_tables():
    """The C ziggurat's ``(R, w, k, f)``: tail start, per-layer scale (256), thresholds
    (256, int64), curve values (257), for the test against :mod:`ftc_gym.noise`."""
    w = np.array([ftc_zig_w[i] for i in range(256)])
    k = np.array([ftc_zig_k[i] for i in range(256)], dtype=np.int64)
    f = np.array([ftc_zig_f[i] for i in range(257)])
    return float(FTC_ZIG_R), w, k, f


# --- argument checks (one helper per check) ------------------------------------------------

cdef Py_ssize_t _length(object a):
    """The length of ``a`` when it is a 1-D array, else -1 (the check that follows names
    what is wrong)."""
    if isinstance(a, np.ndarray) and a.ndim == 1:
        return a.shape[0]
    return -1


cdef void *_address(object a, str name, bint writable) except NULL:
    """The data of the ndarray ``a``, checked C-contiguous (and writeable); an empty
    array's is any non-null address, never dereferenced."""
    if not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>a):
        raise ValueError(f"{name} must be C-contiguous")
    if writable and not cnp.PyArray_ISWRITEABLE(<cnp.ndarray>a):
        raise ValueError(f"{name} must be writeable")
    cdef void *p = cnp.PyArray_DATA(<cnp.ndarray>a)
    return p if p != NULL else <void *>&ftc_types[0]


cdef void *_structs(object a, str name, str type_name, object n, bint writable) except NULL:
    """The data of ``a``, a C-contiguous array of ``n`` struct ``type_name`` (n None: one
    struct, any shape of size 1)."""
    if not isinstance(a, np.ndarray):
        raise TypeError(f"{name} must be a numpy array of dtype {type_name}, got {type(a)}")
    if a.dtype != DTYPES[type_name]:
        raise TypeError(f"{name} must have the dtype of {type_name} (ftc_gym.core), "
                        f"got {a.dtype}")
    if n is None:
        if a.size != 1:
            raise ValueError(f"{name} must hold one {type_name}, got shape {a.shape}")
    elif a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return _address(a, name, writable)


cdef void *_numbers(object a, str name, object dtype, tuple shape, bint writable) except NULL:
    """The data of ``a``, a C-contiguous array of ``dtype`` (native byte order) and
    ``shape``."""
    if not isinstance(a, np.ndarray) or a.dtype != dtype:
        raise TypeError(f"{name} must be a numpy array of dtype {np.dtype(dtype)}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return _address(a, name, writable)


cdef const uint8_t *_mask(object select, str name, Py_ssize_t n) except NULL:
    """The data of ``select``, an ``(n,)`` bool array."""
    return <const uint8_t *>_numbers(select, name, np.bool_, (n,), False)


cdef int _check_index(Py_ssize_t i, Py_ssize_t n) except -1:
    if not 0 <= i < n:
        raise IndexError(f"robot index {i} out of range for {n} robots")
    return 0


cdef const int64_t *_rows(object rows, Py_ssize_t n, Py_ssize_t *k) except NULL:
    """The data of ``rows``: a 1-D C-contiguous int64 array of robot indices in [0, n)."""
    if not isinstance(rows, np.ndarray) or rows.dtype != np.int64 or rows.ndim != 1:
        raise TypeError("rows must be a 1-D numpy int64 array of robot indices")
    if rows.shape[0] and not (0 <= rows.min() and rows.max() < n):
        raise ValueError(f"rows must lie in [0, {n}), got {rows!r}")
    k[0] = rows.shape[0]
    return <const int64_t *>_address(rows, "rows", False)


cdef bint _load_actions(object actions, double *dst, Py_ssize_t n, int nd):
    """Copy ``actions`` into ``dst`` (``n`` x 4 float64) when it is a C-contiguous float32
    or float64 ndarray of native byte order and shape ``(n, 4)`` (``nd`` 2) or ``(4,)``
    (``nd`` 1, n 1): True; else False, nothing copied."""
    if not isinstance(actions, cnp.ndarray):
        return False
    cdef cnp.ndarray a = <cnp.ndarray>actions
    if (cnp.PyArray_NDIM(a) != nd or cnp.PyArray_DIMS(a)[nd - 1] != FTC_WHEELS
            or (nd == 2 and cnp.PyArray_DIMS(a)[0] != n)
            or not cnp.PyArray_IS_C_CONTIGUOUS(a) or not cnp.PyArray_ISNOTSWAPPED(a)):
        return False
    cdef int typ = cnp.PyArray_TYPE(a)
    cdef const float *src32
    cdef Py_ssize_t j
    if typ == cnp.NPY_FLOAT64:
        if cnp.PyArray_DATA(a) != <void *>dst:  # (a policy period steps its own again)
            memcpy(dst, cnp.PyArray_DATA(a), FTC_WHEELS * n * sizeof(double))
    elif typ == cnp.NPY_FLOAT32:
        src32 = <const float *>cnp.PyArray_DATA(a)
        for j in range(FTC_WHEELS * n):
            dst[j] = src32[j]
    else:
        return False
    return True


cdef int _take_actions(object actions, double *dst, Py_ssize_t n, int nd,
                       object convert) except -1:
    """:func:`_load_actions`, else of ``convert(actions)`` (the env's validation: it
    raises ``ValueError`` naming what is wrong, or returns such an array)."""
    if _load_actions(actions, dst, n, nd):
        return 0
    if convert is None:
        shape = f"({n}, {FTC_WHEELS})" if nd == 2 else f"({FTC_WHEELS},)"
        raise TypeError(f"actions must be a C-contiguous float32/float64 array of shape "
                        f"{shape}")
    if not _load_actions(convert(actions), dst, n, nd):
        raise TypeError("convert must return a C-contiguous float64 array of the actions' "
                        "shape")
    return 0


cdef object _non_finite_action(const double *actions, int64_t i, Py_ssize_t n):
    """The error for robot ``i``'s action having a non-finite entry."""
    row = np.array([actions[FTC_WHEELS * i + j] for j in range(FTC_WHEELS)])
    what = "action" if n == 1 else f"actions[{i}]"
    return NonFiniteAction(f"{what} must be finite (wheel commands in [-1, 1]), got {row!r}",
                           i)


cdef int64_t _run(const ftc_pipeline *pl, const ftc_outputs *out) except -2:
    """One ``ftc_pipeline_step``: the first robot whose estimate became non-finite, or -1.
    Raises :class:`NonFiniteAction` (then nothing changed)."""
    cdef int64_t bad, bad_estimate = -1
    if pl.n > 1:
        with nogil:
            bad = ftc_pipeline_step(pl, out, &bad_estimate)
    else:  # one robot: releasing the GIL would cost more than the step's wait
        bad = ftc_pipeline_step(pl, out, &bad_estimate)
    if bad >= 0:
        raise _non_finite_action(pl.actions, bad, pl.n)
    return bad_estimate


# --- checked single calls (tests and offline use) ------------------------------------------

cdef const ftc_params *_world(object params, object images, object path,
                              const ftc_image **im, const ftc_path_point **pp) except NULL:
    """The checked params of a world, its images (``*im``) and path points (``*pp``)."""
    cdef const ftc_params *p = <const ftc_params *>_structs(params, "params", "ftc_params",
                                                           None, False)
    if p.substeps < 1:
        raise ValueError(f"params.substeps must be >= 1 (truth steps per control step), "
                         f"got {p.substeps}")
    if p.n_path_points < 2:
        raise ValueError(f"params.n_path_points must be >= 2, got {p.n_path_points}")
    if p.n_images < 0:
        raise ValueError(f"params.n_images must be >= 0, got {p.n_images}")
    im[0] = <const ftc_image *>_structs(images, "images", "ftc_image", p.n_images, False)
    pp[0] = <const ftc_path_point *>_structs(path, "path", "ftc_path_point",
                                             p.n_path_points, False)
    return p


def step(params, images, path, robots, packets, tasks, actions):
    """One control step of the N robots, in place (checked; :class:`Batch` is the fast
    path). ``actions``: ``(N, 4)`` float64 wheel commands (fractions of the max wheel
    speed). Raises :class:`~ftc_gym.errors.NonFiniteAction` naming the first robot whose
    action is not finite (then nothing changed)."""
    cdef const ftc_image *im
    cdef const ftc_path_point *pp
    cdef const ftc_params *p = _world(params, images, path, &im, &pp)
    cdef Py_ssize_t n = _length(robots)
    cdef ftc_robot *r = <ftc_robot *>_structs(robots, "robots", "ftc_robot", n, True)
    cdef ftc_packet *k = <ftc_packet *>_structs(packets, "packets", "ftc_packet", n, True)
    cdef ftc_task *t = <ftc_task *>_structs(tasks, "tasks", "ftc_task", n, True)
    cdef const double *a = <const double *>_numbers(actions, "actions", np.float64,
                                                    (n, FTC_WHEELS), False)
    cdef int64_t bad
    with nogil:
        bad = ftc_step(p, im, pp, r, k, t, a, n, 1)
    if bad >= 0:
        raise _non_finite_action(a, bad, n)


def reset(params, images, path, robots, packets, tasks, select):
    """At a reset of the robots where ``select`` (``(N,)`` bool): their packets at the
    current true state (not moving) and their task state at the current progress."""
    cdef const ftc_image *im
    cdef const ftc_path_point *pp
    cdef const ftc_params *p = _world(params, images, path, &im, &pp)
    cdef Py_ssize_t n = _length(robots)
    cdef ftc_robot *r = <ftc_robot *>_structs(robots, "robots", "ftc_robot", n, True)
    cdef ftc_packet *k = <ftc_packet *>_structs(packets, "packets", "ftc_packet", n, True)
    cdef ftc_task *t = <ftc_task *>_structs(tasks, "tasks", "ftc_task", n, True)
    cdef const uint8_t *s = _mask(select, "select", n)
    with nogil:
        ftc_reset(p, im, pp, r, k, t, s, n)


def outcomes(reward_params, robots, tasks, out):
    """The outcome of each robot's last control step (``ftc_outcomes``; checked): from
    ``tasks`` (``(N,)`` ``ftc_task``) and ``robots``' ticks, into ``out`` (``(N,)``
    ``ftc_outcome``, whose episode flags carry over), with ``reward_params``."""
    cdef Py_ssize_t n = _length(robots)
    cdef const ftc_reward_params *rp = <const ftc_reward_params *>_structs(
        reward_params, "reward_params", "ftc_reward_params", None, False)
    cdef const ftc_robot *r = <const ftc_robot *>_structs(robots, "robots", "ftc_robot", n,
                                                          False)
    cdef const ftc_task *t = <const ftc_task *>_structs(tasks, "tasks", "ftc_task", n, False)
    cdef ftc_outcome *o = <ftc_outcome *>_structs(out, "out", "ftc_outcome", n, True)
    ftc_outcomes(rp, r, t, o, n)


def camera_select(params, images, double x, double y, double theta):
    """``(image index, distance to its centre in in)`` seen from the pose ``(x, y, theta)``
    (in, in, rad); ``(-1, nan)`` when no image is in view."""
    cdef const ftc_params *p = <const ftc_params *>_structs(params, "params", "ftc_params",
                                                           None, False)
    cdef const ftc_image *im = <const ftc_image *>_structs(images, "images", "ftc_image",
                                                          p.n_images, False)
    cdef double d = float("nan")
    k = ftc_camera_select(p, im, x, y, theta, &d)
    return int(k), float(d)


def project_on_path(path, double px, double py, double s_prev, double back, double ahead):
    """``(s, cross_track, segment)`` of the path point nearest ``(px, py)`` (in) within the
    arc-length window ``[s_prev - back, s_prev + ahead]`` (in)."""
    cdef Py_ssize_t n = _length(path)
    if n < 2:
        raise ValueError("path must be a 1-D array of at least 2 ftc_path_point")
    cdef const ftc_path_point *pp = <const ftc_path_point *>_structs(
        path, "path", "ftc_path_point", n, False)
    cdef double s = 0.0, ct = 0.0
    seg = ftc_project_on_path(pp, n, px, py, s_prev, back, ahead, &s, &ct)
    return float(s), float(ct), int(seg)


def wrap_angle(double a):
    """``a`` (rad) wrapped to (-pi, pi]."""
    return ftc_wrap_angle(a)


def chi2_quantile(double p, double dof):
    """The ``p`` quantile of chi-square with ``dof`` degrees of freedom (``ftc_chi2_quantile``;
    NaN outside 0 < p < 1, dof > 0)."""
    return ftc_chi2_quantile(p, dof)


def draw_normals(robots, Py_ssize_t i, int64_t stream, Py_ssize_t n):
    """``n`` standard normals from stream ``stream`` (0 process, 1 encoder, 2 camera) of
    robot ``robots[i]``, advancing it."""
    cdef Py_ssize_t m = _length(robots)
    cdef ftc_robot *r = <ftc_robot *>_structs(robots, "robots", "ftc_robot", m, True)
    _check_index(i, m)
    if not 0 <= stream < FTC_STREAMS:
        raise ValueError(f"stream must be 0, 1 or 2, got {stream}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    out = np.empty(n)
    cdef double[::1] o = out
    if n:
        ftc_draw_normals(r + i, stream, &o[0], n)
    return out


cdef int _draw_words(object bit_generator, uint64_t *words) except -1:
    """``words[0 .. FTC_STREAMS * FTC_STREAM_WORDS)`` <- the next raw outputs of a numpy
    ``BitGenerator`` (as its ``random_raw(12)``, under its lock): a robot's noise
    streams' states."""
    cdef bitgen_t *bg = <bitgen_t *>PyCapsule_GetPointer(bit_generator.capsule,
                                                        "BitGenerator")
    cdef int j
    with bit_generator.lock:
        for j in range(FTC_STREAMS * FTC_STREAM_WORDS):
            words[j] = bg.next_raw(bg.state)
    return 0


cdef int _diagonal(object variance, double *cov) except -1:
    """``cov`` (6 x 6, row-major) <- the diagonal matrix of ``variance`` (``(6,)``)."""
    cdef const double *v = <const double *>_numbers(variance, "initial_variance",
                                                    np.float64, (FTC_STATE_DIM,), False)
    cdef int j
    memset(cov, 0, FTC_STATE_DIM * FTC_STATE_DIM * sizeof(double))
    for j in range(FTC_STATE_DIM):
        cov[(FTC_STATE_DIM + 1) * j] = v[j]
    return 0


# --- handles: checked arrays, one C call per control step ----------------------------------

cdef Py_ssize_t _step_actions(ftc_pipeline *pl, object actions, object pending,
                              Outputs outputs, object convert, Filter flt) except -1:
    """One control step of ``pl`` from ``actions`` (``(N, 4)``; :func:`_take_actions`)
    with the rows where ``pending`` (``(N,)`` bool, or None) set to 0, each robot's share
    of the return written into ``outputs`` (or None): the pending count. Raises
    :class:`NonFiniteAction`, or ``flt``'s :class:`NonFiniteEstimate`."""
    cdef Py_ssize_t n = pl.n, i, count = 0
    cdef int j
    cdef double *dst = <double *>pl.actions
    _take_actions(actions, dst, n, 2, convert)
    cdef const uint8_t *pend
    if pending is not None:
        pend = _mask(pending, "pending", n)
        for i in range(n):
            if pend[i]:
                count += 1
                for j in range(FTC_WHEELS):
                    dst[FTC_WHEELS * i + j] = 0.0
    cdef const ftc_outputs *out = NULL
    if outputs is not None:
        out = outputs._target(n)
    cdef int64_t bad_estimate = _run(pl, out)
    if bad_estimate >= 0:
        raise flt.non_finite(bad_estimate)
    return count


cdef class _Stages:
    """The ``ftc_pipeline`` a handle fills once and steps (:class:`Batch`,
    :class:`Pipeline`)."""

    cdef ftc_pipeline stages

    @property
    def threads(self):
        """OpenMP threads of :meth:`step` (1: none); results do not depend on it."""
        return self.stages.threads

    @threads.setter
    def threads(self, int value):
        self.stages.threads = value


cdef class Batch(_Stages):
    """N robots' simulation arrays, checked once, stepped by one C call (~tens of ns of
    overhead): the stages of ``ftc_pipeline`` without the filter.

    Holds references to every array it was given (they stay alive and are never
    reallocated while it lives). Write the actions into :attr:`actions` (``(N, 4)``
    float64) before :meth:`step`. With ``readings`` (``(N, 7)`` float32), each step and
    reset also writes the packets' readings there (the raw observation: encoders, camera
    fix, camera valid). With ``reward_params`` (one ``ftc_reward_params``) and
    ``outcomes`` (``(N,)`` ``ftc_outcome``), each step also writes every robot's outcome
    (reward terms, termination; ``ftc_outcomes``). The params' ``n_images``,
    ``n_path_points`` and ``substeps`` must not change afterwards (they are checked
    against the arrays once).
    """

    cdef readonly object params, images, path, robots, packets, tasks, actions, readings
    cdef readonly object reward_params, outcomes
    cdef readonly Py_ssize_t n

    def __init__(self, params, images, path, robots, packets, tasks, actions, readings=None,
                 reward_params=None, outcomes=None):
        cdef ftc_pipeline *pl = &self.stages
        memset(pl, 0, sizeof(ftc_pipeline))
        pl.params = _world(params, images, path, &pl.images, &pl.path)
        cdef Py_ssize_t n = _length(robots)
        pl.robots = <ftc_robot *>_structs(robots, "robots", "ftc_robot", n, True)
        pl.packets = <ftc_packet *>_structs(packets, "packets", "ftc_packet", n, True)
        pl.tasks = <ftc_task *>_structs(tasks, "tasks", "ftc_task", n, True)
        pl.actions = <const double *>_numbers(actions, "actions", np.float64,
                                              (n, FTC_WHEELS), True)
        if readings is not None:
            pl.readings = <float *>_numbers(readings, "readings", np.float32,
                                            (n, FTC_READINGS), True)
        if (reward_params is None) != (outcomes is None):
            raise ValueError("reward_params and outcomes go together (both or neither)")
        if outcomes is not None:
            pl.reward_params = <const ftc_reward_params *>_structs(
                reward_params, "reward_params", "ftc_reward_params", None, False)
            pl.outcomes = <ftc_outcome *>_structs(outcomes, "outcomes", "ftc_outcome", n,
                                                  True)
        pl.n = n
        pl.threads = 1
        self.n = n
        self.readings = readings
        self.reward_params, self.outcomes = reward_params, outcomes
        self.params, self.images, self.path = params, images, path
        self.robots, self.packets, self.tasks, self.actions = robots, packets, tasks, actions

    def step(self):
        """One control step of all robots from :attr:`actions`. Raises
        :class:`~ftc_gym.errors.NonFiniteAction` naming the first robot whose action is
        not finite (then nothing changed)."""
        _run(&self.stages, NULL)

    def step_actions(self, actions, pending, Outputs outputs, convert=None):
        """:meth:`step` from ``actions`` (copied into :attr:`actions`; anything but an
        ``(N, 4)`` C-contiguous float32/float64 ndarray of native byte order goes through
        ``convert`` first), with the rows where ``pending`` (``(N,)`` bool, or None) set
        to 0, each robot's outcome and raw entries written into ``outputs`` (or None):
        the pending count."""
        return _step_actions(&self.stages, actions, pending, outputs, convert, None)

    cdef ftc_outcome *_outcome(self, Py_ssize_t i):
        return NULL if self.stages.outcomes == NULL else &self.stages.outcomes[i]

    def start(self, Py_ssize_t i, state, double progress, rng_words):
        """Put robot ``i`` at the start of an episode (``ftc_start``): true ``state`` (a
        ``(6,)`` float64 array), at rest, its noise streams' states ``rng_words``
        (``(12,)`` uint64: process, encoder, camera), the world's noise model, its task
        state cleared at arc length ``progress`` (in) and, when bound, its outcome
        cleared."""
        _check_index(i, self.n)
        cdef const double *st = <const double *>_numbers(state, "state", np.float64,
                                                         (FTC_STATE_DIM,), False)
        cdef const uint64_t *w = <const uint64_t *>_numbers(
            rng_words, "rng_words", np.uint64, (FTC_STREAMS * FTC_STREAM_WORDS,), False)
        ftc_start(self.stages.params, &self.stages.robots[i], &self.stages.tasks[i],
                  self._outcome(i), st, progress, w)

    def start_drawn(self, Py_ssize_t i, state, double progress, bit_generator):
        """:meth:`start` with the noise streams' states drawn from ``bit_generator`` (a
        numpy ``BitGenerator``, the env's ``np_random.bit_generator``): its next 12 raw
        outputs, as :meth:`ftc_gym.noise.NoiseStreams.reset_robot` draws them."""
        _check_index(i, self.n)
        cdef const double *st = <const double *>_numbers(state, "state", np.float64,
                                                         (FTC_STATE_DIM,), False)
        cdef uint64_t words[FTC_STREAMS * FTC_STREAM_WORDS]
        _draw_words(bit_generator, words)
        ftc_start(self.stages.params, &self.stages.robots[i], &self.stages.tasks[i],
                  self._outcome(i), st, progress, words)

    def reset(self, select):
        """Packets and task state of the robots where ``select`` (``(N,)`` bool) at their
        current true state and progress (see :func:`reset`), and their readings."""
        cdef const uint8_t *s = _mask(select, "select", self.n)
        self._reset(s, True)

    cdef void _reset(self, const uint8_t *select, bint every_reading) noexcept:
        # sensed and task state where select; the readings there (or of every robot)
        cdef const ftc_pipeline *pl = &self.stages
        cdef Py_ssize_t i
        with nogil:
            ftc_reset(pl.params, pl.images, pl.path, pl.robots, pl.packets, pl.tasks, select,
                      pl.n)
            if pl.readings != NULL:
                for i in range(pl.n):
                    if every_reading or select[i]:
                        ftc_readings(&pl.packets[i], &pl.readings[FTC_READINGS * i])


cdef class Filter:
    """A built-in estimator over N robots (``filter_params.kind``: the paper's EKF, the
    UKF or the particle filter): one C call per control step (:meth:`step`) from the
    ``(N,)`` ``packets`` (``ftc_packet``), the filter's only input; ``ekf`` (``(N,)``
    ``ftc_ekf``) is updated in place. The particle filter's own arrays: ``particles``
    (``(N * filter_params.particles,)`` ``ftc_particle``) and ``pf`` (``(N,)``
    ``ftc_pf_state``: its streams, seeded before a reset); None for the others. With
    latency compensation (``filter_params.history`` > 0) ``history``
    (``(N * filter_params.history,)`` ``ftc_hist``) holds each robot's ring of past
    steps, and for the particle filter ``history_particles``
    (``(N * filter_params.history * filter_params.particles,)`` ``ftc_particle``) its
    particles at each; else None. ``filter_params`` (``ftc_filter_params``) and
    ``images`` are its constants. All are checked once and referenced while this object
    lives; the params' counts must not change afterwards.
    """

    cdef readonly object filter_params, images, packets, ekf, particles, pf, history
    cdef readonly object history_particles
    cdef const ftc_filter_params *c_params
    cdef const ftc_image *c_images
    cdef const ftc_packet *c_packets
    cdef ftc_ekf *c_ekf
    cdef ftc_particle *c_particles
    cdef ftc_pf_state *c_pf
    cdef ftc_hist *c_history
    cdef ftc_particle *c_history_particles
    cdef readonly Py_ssize_t n
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, filter_params, images, packets, ekf, particles=None, pf=None,
                 history=None, history_particles=None):
        cdef const ftc_filter_params *fp = _filter_params(filter_params)
        self.c_params = fp
        self.c_images = <const ftc_image *>_structs(images, "images", "ftc_image",
                                                    fp.n_images, False)
        cdef Py_ssize_t n = _length(packets)
        self.c_packets = <const ftc_packet *>_structs(packets, "packets", "ftc_packet", n,
                                                      False)
        self.c_ekf = <ftc_ekf *>_structs(ekf, "ekf", "ftc_ekf", n, True)
        self.c_particles, self.c_pf = NULL, NULL
        if fp.kind == FTC_EST_PF:
            self.c_particles = <ftc_particle *>_structs(
                particles, "particles", "ftc_particle", n * fp.particles, True)
            self.c_pf = <ftc_pf_state *>_structs(pf, "pf", "ftc_pf_state", n, True)
        elif particles is not None or pf is not None:
            raise ValueError("particles and pf are the particle filter's: pass None")
        self.c_history, self.c_history_particles = NULL, NULL
        if fp.history > 0:
            self.c_history = <ftc_hist *>_structs(history, "history", "ftc_hist",
                                                  n * fp.history, True)
            if fp.kind == FTC_EST_PF:
                self.c_history_particles = <ftc_particle *>_structs(
                    history_particles, "history_particles", "ftc_particle",
                    n * fp.history * fp.particles, True)
        if (history is not None and fp.history == 0) or (
                history_particles is not None and self.c_history_particles == NULL):
            raise ValueError("history and history_particles are latency compensation's "
                             "(filter_params.history > 0; the particles the PF's): pass None")
        self.n = n
        self.threads = 1
        self.filter_params, self.images = filter_params, images
        self.packets, self.ekf = packets, ekf
        self.particles, self.pf, self.history = particles, pf, history
        self.history_particles = history_particles

    def step(self):
        """One filter step of all robots from their packets. Raises
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` (:meth:`non_finite`) naming the
        first robot whose estimate became non-finite (its ``ekf["bad"]`` is 1), after
        every robot was stepped."""
        cdef int64_t first_bad
        with nogil:
            first_bad = ftc_filter_step(self.c_params, self.c_images, self.c_packets,
                                        self.c_ekf, self.c_particles, self.c_pf,
                                        self.c_history, self.c_history_particles, self.n,
                                        self.threads)
        if first_bad >= 0:
            raise self.non_finite(first_bad)

    def non_finite(self, Py_ssize_t robot):
        """The error for robot ``robot``'s estimate having become non-finite: a
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming its mean and packet."""
        name = ESTIMATOR_NAMES[self.c_params.kind]
        # (the UKF and the PF also stop when their covariance is no longer positive
        # semidefinite: their sigma points and draws need its factor)
        lost = "" if self.c_params.kind == FTC_EST_EKF else " (or its covariance indefinite)"
        return NonFiniteEstimate(
            f"the {name} estimate of robot {robot} became non-finite{lost}: "
            f"{self.ekf['mean'][robot]!r} (packet {self.packets[robot]!r})", robot)

    def series(self, packets, steps):
        """Robot 0's filter over a log: one step per row of ``packets`` (``(T,)``
        ``ftc_packet``) in turn, the filter's state after each written to ``steps``
        (``(T,)`` ``ftc_ekf``). Returns -1, or the first row whose estimate became
        non-finite (the rows up to it written)."""
        cdef Py_ssize_t T = _length(packets)
        cdef const ftc_packet *pk = <const ftc_packet *>_structs(packets, "packets",
                                                                 "ftc_packet", T, False)
        cdef ftc_ekf *out = <ftc_ekf *>_structs(steps, "steps", "ftc_ekf", T, True)
        cdef int64_t bad
        with nogil:
            bad = ftc_filter_series(self.c_params, self.c_images, pk, T, self.c_ekf,
                                    self.c_particles, self.c_pf, self.c_history,
                                    self.c_history_particles, out)
        return bad

    def reset(self, rows, mean0, cov0):
        """Start the filters of ``rows`` (int64 indices, ``(k,)``) at ``mean0`` (``(k, 6)``)
        with covariance ``cov0`` (``(k, 6, 6)``); the particle filter draws its particles
        from its robots' streams (``pf["rng"]``)."""
        cdef Py_ssize_t k = 0
        cdef const int64_t *r = _rows(rows, self.n, &k)
        cdef const double *m = <const double *>_numbers(mean0, "mean0", np.float64,
                                                        (k, FTC_STATE_DIM), False)
        cdef const double *c = <const double *>_numbers(
            cov0, "cov0", np.float64, (k, FTC_STATE_DIM, FTC_STATE_DIM), False)
        with nogil:
            ftc_filter_reset(self.c_params, r, k, m, c, self.c_ekf, self.c_particles,
                             self.c_pf)


#: The built-in estimators' names in the C core's order (ftc_gym.core.ESTIMATOR_KINDS).
ESTIMATOR_NAMES = ("EKF", "UKF", "PF")


cdef const ftc_filter_params *_filter_params(object filter_params) except NULL:
    """The checked ``ftc_filter_params`` of ``filter_params``."""
    cdef const ftc_filter_params *fp = <const ftc_filter_params *>_structs(
        filter_params, "filter_params", "ftc_filter_params", None, False)
    if not FTC_MODE_MODEL <= fp.mode <= FTC_MODE_MODEL_ODOMETRY_CAMERA:
        raise ValueError(f"filter_params.mode must be 0-3 (model, odometry, "
                         f"model+odometry, model+odometry+camera), got {fp.mode}")
    if fp.n_images < 0:
        raise ValueError(f"filter_params.n_images must be >= 0, got {fp.n_images}")
    if not 0 <= fp.kind < FTC_ESTIMATORS:
        raise ValueError(f"filter_params.kind must be 0-{FTC_ESTIMATORS - 1} "
                         f"{ESTIMATOR_NAMES}, got {fp.kind}")
    if fp.substeps < 1 or not fp.dt > 0.0:
        raise ValueError(f"filter_params.substeps must be >= 1 and dt > 0 s, got "
                         f"{fp.substeps} and {fp.dt}")
    if fp.kind == FTC_EST_PF and fp.particles < 1:
        raise ValueError(f"filter_params.particles must be >= 1, got {fp.particles}")
    if fp.history < 0:
        raise ValueError(f"filter_params.history must be >= 0 filter steps, got {fp.history}")
    return fp


cdef class Assessor:
    """Scoring (error, NEES, NIS and the episode's accumulators: the only layer that sees
    truth and estimate) and the policy features of N robots, one C call per control step.

    ``ekf`` (``(N,)`` ``ftc_ekf``) holds the estimate to assess: the paper's filter's own
    array, or one a Python estimator's mean and covariance are copied into; ``robots``
    (``ftc_robot``) the truth. ``score`` and ``features`` are updated in place.
    """

    cdef readonly object feature_params, path, ekf, robots, score, features
    cdef const ftc_feature_params *c_params
    cdef const ftc_path_point *c_path
    cdef const ftc_ekf *c_ekf
    cdef const ftc_robot *c_robots
    cdef ftc_score *c_score
    cdef ftc_features *c_features
    cdef readonly Py_ssize_t n
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, feature_params, path, ekf, robots, score, features):
        cdef const ftc_feature_params *tp = <const ftc_feature_params *>_structs(
            feature_params, "feature_params", "ftc_feature_params", None, False)
        if tp.n_path_points < 2:
            raise ValueError(f"feature_params.n_path_points must be >= 2, got "
                             f"{tp.n_path_points}")
        if not tp.path_length > 0.0:
            raise ValueError(f"feature_params.path_length must be > 0 (in), got "
                             f"{tp.path_length}")
        self.c_params = tp
        self.c_path = <const ftc_path_point *>_structs(path, "path", "ftc_path_point",
                                                       tp.n_path_points, False)
        cdef Py_ssize_t n = _length(ekf)
        self.c_ekf = <const ftc_ekf *>_structs(ekf, "ekf", "ftc_ekf", n, False)
        self.c_robots = <const ftc_robot *>_structs(robots, "robots", "ftc_robot", n, False)
        self.c_score = <ftc_score *>_structs(score, "score", "ftc_score", n, True)
        self.c_features = <ftc_features *>_structs(features, "features", "ftc_features", n,
                                                   True)
        self.n = n
        self.threads = 1
        self.feature_params, self.path, self.ekf = feature_params, path, ekf
        self.robots, self.score, self.features = robots, score, features

    def step(self):
        """Score and features of all robots whose ``ekf["bad"]`` is 0."""
        with nogil:
            ftc_assess(self.c_params, self.c_path, self.c_ekf, self.c_robots, self.c_score,
                       self.c_features, self.n, self.threads)

    def reset(self, rows, progress0):
        """Clear the score of ``rows`` (int64 indices, ``(k,)``) and start their features at
        ``progress0`` (``(k,)``, in) from the (just reset) estimate, or from the true state
        for the oracle observation."""
        cdef Py_ssize_t k = 0
        cdef const int64_t *r = _rows(rows, self.n, &k)
        cdef const double *p = <const double *>_numbers(progress0, "progress0", np.float64,
                                                        (k,), False)
        with nogil:
            ftc_assess_reset(self.c_params, self.c_path, self.c_ekf, self.c_robots, r, k, p,
                             self.c_score, self.c_features)


cdef class Pipeline(_Stages):
    """The whole control step of N robots with the paper's EKF in one C call
    (``ftc_pipeline_step``): the simulation of ``batch``, the filter step of ``flt`` and
    the scoring and features of ``assessor``, robot by robot in one pass (one parallel
    region with threads). The three must be bound to each other's arrays (the filter
    reads the batch's packets, the assessor the filter's ``ekf`` and the batch's robots).
    The numbers equal those of the three separate steps.
    """

    cdef readonly Batch batch
    cdef readonly Filter flt
    cdef readonly Assessor assessor

    def __init__(self, Batch batch, Filter flt, Assessor assessor):
        if flt.c_packets != batch.stages.packets or flt.n != batch.n:
            raise ValueError("flt must read batch's packets")
        if assessor.c_ekf != flt.c_ekf or assessor.c_robots != batch.stages.robots:
            raise ValueError("assessor must read flt's ekf array and batch's robots")
        self.batch, self.flt, self.assessor = batch, flt, assessor
        self.stages = batch.stages
        self.stages.filter_params = flt.c_params
        self.stages.filter_images = flt.c_images
        self.stages.ekf = flt.c_ekf
        self.stages.particles = flt.c_particles
        self.stages.pf = flt.c_pf
        self.stages.history = flt.c_history
        self.stages.history_particles = flt.c_history_particles
        self.stages.feature_params = assessor.c_params
        self.stages.feature_path = assessor.c_path
        self.stages.score = assessor.c_score
        self.stages.features = assessor.c_features
        self.stages.threads = 1

    def reset(self, select, initial_variance):
        """Start the robots where ``select`` (``(N,)`` bool): the filter at each robot's
        true state with ``initial_variance`` (``(6,)``) on its covariance's diagonal, the
        score cleared and the features from the task's progress (the filter's and the
        assessor's resets with those arguments, in one call)."""
        cdef Py_ssize_t i
        cdef const uint8_t *sel = _mask(select, "select", self.batch.n)
        cdef double cov[FTC_STATE_DIM * FTC_STATE_DIM]
        _diagonal(initial_variance, cov)
        for i in range(self.batch.n):
            if sel[i]:
                self._start_row(i, cov)

    cdef void _start_row(self, int64_t i, const double *cov) noexcept:
        # robot i's filter at its true state with covariance cov (36), its score cleared,
        # its features from the task's progress
        cdef const ftc_pipeline *pl = &self.stages
        ftc_filter_reset(pl.filter_params, &i, 1, pl.robots[i].state, cov, pl.ekf,
                         pl.particles, pl.pf)
        ftc_assess_reset(pl.feature_params, pl.feature_path, pl.ekf, pl.robots, &i, 1,
                         &pl.tasks[i].progress, pl.score, pl.features)

    def step(self, Outputs outputs=None):
        """One control step from ``batch.actions``; the batch's readings and outcomes are
        written in the same pass and, with ``outputs`` (for this batch's N robots), each
        robot's share of the env's return. Raises
        :class:`~ftc_gym.errors.NonFiniteAction` (then nothing changed) or, after the
        step, the filter's :class:`~ftc_gym.estimation.base.NonFiniteEstimate` naming the
        first robot whose estimate became non-finite."""
        cdef const ftc_outputs *out = NULL
        if outputs is not None:
            out = outputs._target(self.batch.n)
        cdef int64_t bad_estimate = _run(&self.stages, out)
        if bad_estimate >= 0:
            raise self.flt.non_finite(bad_estimate)

    def step_actions(self, actions, pending, Outputs outputs, convert=None):
        """:meth:`step` from ``actions``, as :meth:`Batch.step_actions` (the estimate's
        entries and the features written into ``outputs`` too): the pending count."""
        return _step_actions(&self.stages, actions, pending, outputs, convert, self.flt)

    def restart(self, select, generators, start, double progress, initial_variance,
                Outputs outputs=None):
        """Start a new episode of each robot ``i`` where ``select`` (``(N,)`` bool) from the
        path's ``start`` (``(6,)``) at arc length ``progress`` (in): its noise streams'
        states the next 12 raw outputs of ``generators[i].bit_generator`` (the sub-env's
        ``np_random``; as :meth:`ftc_gym.noise.NoiseStreams.reset_robot` draws them),
        sensed, its filter at the true state with ``initial_variance`` on the diagonal,
        the score cleared, the features from the progress, and with ``outputs`` its
        entries rewritten. In one call, the reset sequence of
        :func:`ftc_gym.env.start_episode`, ``CoreSimulator.reset`` and
        ``Localization.reset`` for a world without random starts or randomization (the
        tests hold the two equal)."""
        cdef Batch b = self.batch
        cdef Py_ssize_t n = b.n
        cdef const uint8_t *sel = _mask(select, "select", n)
        if len(generators) != n:
            raise ValueError(f"generators must hold one per robot ({n}), got "
                             f"{len(generators)}")
        cdef const double *st = <const double *>_numbers(start, "start", np.float64,
                                                         (FTC_STATE_DIM,), False)
        cdef double cov[FTC_STATE_DIM * FTC_STATE_DIM]
        _diagonal(initial_variance, cov)
        if outputs is not None:
            outputs._target(n)
        cdef uint64_t words[FTC_STREAMS * FTC_STREAM_WORDS]
        cdef int64_t i
        for i in range(n):
            if sel[i]:
                _draw_words(generators[i].bit_generator, words)
                ftc_start(b.stages.params, &b.stages.robots[i], &b.stages.tasks[i],
                          b._outcome(i), st, progress, words)
        b._reset(sel, False)  # sensed, task state, readings
        for i in range(n):
            if sel[i]:
                self._start_row(i, cov)
                if outputs is not None:
                    outputs._write(b, self.assessor, i, True)


# --- pure pursuit (pursuit.h) -------------------------------------------------------------

cdef class Pursuit:
    """Pure pursuit of N robots on one path (``ftc_pursuit_step``): the arrays checked once,
    then one C call per control step.

    ``params``: one ``ftc_pursuit_params``; ``path``: its ``n_path_points``
    ``ftc_path_point``; ``headings``: ``(n_path_points,)`` float64 waypoint headings (rad,
    NaN: face the direction of travel); ``ctrl``: ``(N,)`` ``ftc_pursuit``, the robots'
    controller states (all zeros: a fresh start), updated in place. Write the poses into
    :attr:`poses` (``(N, 3)`` float64: x, y in, theta rad) before :meth:`step`, which writes
    the wheel commands into :attr:`out` (``(N, 4)`` float64, fractions of the max wheel
    speed). Holds references to every array; the params must not change afterwards.
    """

    cdef readonly object params, path, headings, ctrl, poses, out
    cdef const ftc_pursuit_params *c_params
    cdef const ftc_path_point *c_path
    cdef const double *c_headings
    cdef ftc_pursuit *c_ctrl
    cdef const double *c_poses
    cdef double *c_out
    cdef readonly Py_ssize_t n

    def __init__(self, params, path, headings, ctrl, poses, out):
        cdef const ftc_pursuit_params *p = <const ftc_pursuit_params *>_structs(
            params, "params", "ftc_pursuit_params", None, False)
        if p.n_path_points < 2:
            raise ValueError(f"params.n_path_points must be >= 2, got {p.n_path_points}")
        if p.segments_ahead < 0:
            raise ValueError(f"params.segments_ahead must be >= 0, got {p.segments_ahead}")
        for name, v in (("wrap_heading", p.wrap_heading),
                        ("reference_search", p.reference_search)):
            if v not in (0, 1):
                raise ValueError(f"params.{name} must be 0 or 1, got {v}")
        if not 0.0 < p.radius < float("inf"):
            raise ValueError(f"params.radius must be finite and > 0 (in), got {p.radius}")
        if not 0.0 < p.max_wheel_speed < float("inf"):
            raise ValueError(f"params.max_wheel_speed must be finite and > 0 (rad/s), got "
                             f"{p.max_wheel_speed}")
        m = p.n_path_points
        self.c_path = <const ftc_path_point *>_structs(path, "path", "ftc_path_point", m,
                                                       False)
        self.c_headings = <const double *>_numbers(headings, "headings", np.float64, (m,),
                                                   False)
        cdef Py_ssize_t n = _length(ctrl)
        self.c_ctrl = <ftc_pursuit *>_structs(ctrl, "ctrl", "ftc_pursuit", n, True)
        self.c_poses = <const double *>_numbers(poses, "poses", np.float64, (n, 3), False)
        self.c_out = <double *>_numbers(out, "out", np.float64, (n, FTC_WHEELS), True)
        self.c_params = p
        self.n = n
        self.params, self.path, self.headings = params, path, headings
        self.ctrl, self.poses, self.out = ctrl, poses, out

    def step(self):
        """Wheel commands :attr:`out` for :attr:`poses`, updating :attr:`ctrl`. Raises
        ValueError (and changes nothing) if a robot's ``segment`` is not a segment of the
        path."""
        cdef Py_ssize_t i
        cdef int64_t nseg = self.c_params.n_path_points - 1
        for i in range(self.n):
            if not 0 <= self.c_ctrl[i].segment < nseg:
                raise ValueError(f"ctrl[{i}].segment must be in [0, {nseg}), got "
                                 f"{self.c_ctrl[i].segment}")
        with nogil:
            ftc_pursuit_step(self.c_params, self.c_path, self.c_headings, self.c_poses,
                             self.c_ctrl, self.c_out, self.n)


# --- the envs' return values, built from the schema (ftc_output_table) --------------------

cdef inline Py_ssize_t _itemsize(char kind) noexcept:
    if kind == b'b':
        return 1
    if kind == b'g':
        return sizeof(float)
    return 8  # double, int64_t


cdef inline int _typenum(char kind) noexcept:
    if kind == b'f':
        return cnp.NPY_FLOAT64
    if kind == b'i':
        return cnp.NPY_INT64
    if kind == b'b':
        return cnp.NPY_BOOL
    return cnp.NPY_FLOAT32


cdef inline cnp.ndarray _new(int nd, Py_ssize_t n, Py_ssize_t m, int typ):
    cdef cnp.npy_intp d[2]
    d[0] = n
    d[1] = m
    return cnp.PyArray_SimpleNew(nd, d, typ)


cdef class Schema:
    """The names of the return schema: the outputs' ``info`` keys and their ``"_key"``
    masks (``ftc_output_table``), the reward terms' and the episode ends' names (the
    env's, :mod:`ftc_gym.schema`: ``term_names`` in ``enum ftc_term``'s order,
    ``end_names`` in ``enum ftc_end``'s)."""

    cdef readonly tuple names
    cdef readonly tuple term_names
    cdef readonly tuple end_names
    cdef object end_name_array
    cdef dict mask_keys
    cdef dict index

    def __init__(self, term_names, end_names):
        term_names, end_names = tuple(term_names), tuple(end_names)
        if len(term_names) != FTC_TERMS:
            raise ValueError(f"term_names must name the {FTC_TERMS} reward terms (enum "
                             f"ftc_term), got {term_names!r}")
        if len(end_names) != FTC_ENDS:
            raise ValueError(f"end_names must name the {FTC_ENDS} episode ends (enum "
                             f"ftc_end), got {end_names!r}")
        self.term_names, self.end_names = term_names, end_names
        self.end_name_array = np.array(end_names, dtype=object)
        cdef int k
        self.names = tuple(ftc_output_table[k].name.decode() for k in range(FTC_OUTPUTS))
        self.index = {name: k for k, name in enumerate(self.names)}
        self.mask_keys = {key: "_" + key for key in self.names + ("randomization",)}


cdef class Outputs:
    """New arrays for one step's outputs of N robots: one per output of each group asked
    for (``outcome``, ``raw``, ``estimate``, ``features``; ``schema``'s table), each on
    its own 64-byte cache lines (threads writing neighbouring robots share no line at a
    chunk boundary of whole lines). The C step fills them robot by robot while it runs
    (:meth:`Pipeline.step_actions`, :meth:`Batch.step_actions`), :meth:`fill` afterwards
    from the structs, both by ``ftc_write_outputs``. ``outputs[name]`` is an output's
    array; ``dt``: the truth step (s) of ``time``.
    """

    cdef ftc_outputs o
    cdef readonly Schema schema
    cdef readonly Py_ssize_t n
    cdef bint groups[FTC_GROUPS]
    cdef list arrays
    cdef object _terms

    def __init__(self, Schema schema, Py_ssize_t n, double dt, bint outcome=True,
                 bint raw=True, bint estimate=True, bint features=False):
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        memset(&self.o, 0, sizeof(self.o))
        self.schema, self.n = schema, n
        self.o.n = n
        self.o.dt = dt
        self.groups[FTC_GROUP_OUTCOME] = outcome
        self.groups[FTC_GROUP_RAW] = raw
        self.groups[FTC_GROUP_ESTIMATE] = estimate
        self.groups[FTC_GROUP_FEATURES] = features
        self._allocate()

    cdef void _allocate(self):
        # one buffer for every output of the groups asked for, each on whole cache lines
        cdef Py_ssize_t offsets[FTC_OUTPUTS]
        cdef Py_ssize_t total = 0, per_robot
        cdef int k
        cdef const ftc_output_info *t
        for k in range(FTC_OUTPUTS):
            t = &ftc_output_table[k]
            offsets[k] = -1
            if self.groups[t.group]:
                offsets[k] = total
                per_robot = _itemsize(t.kind) * (t.width if t.width > 0 else 1)
                total += (per_robot * self.n + 63) & ~63
        cdef cnp.npy_intp size = total + 64
        cdef cnp.ndarray buf = cnp.PyArray_SimpleNew(1, &size, cnp.NPY_UINT8)
        cdef char *base = <char *>((<uintptr_t>cnp.PyArray_DATA(buf) + 63) & ~(<uintptr_t>63))
        cdef cnp.npy_intp d[2]
        cdef cnp.dtype descr
        self.arrays = [None] * FTC_OUTPUTS
        for k in range(FTC_OUTPUTS):
            if offsets[k] < 0:
                continue
            t = &ftc_output_table[k]
            d[0] = t.width if t.by_row else self.n
            d[1] = self.n if t.by_row else t.width
            descr = cnp.PyArray_DescrFromType(_typenum(t.kind))
            Py_INCREF(descr)  # PyArray_NewFromDescr steals it
            a = PyArray_NewFromDescr(<PyTypeObject *>np.ndarray, descr, 2 if t.width else 1,
                                     d, NULL, base + offsets[k], cnp.NPY_ARRAY_CARRAY, None)
            cnp.set_array_base(a, buf)
            self.arrays[k] = a
            self.o.data[k] = base + offsets[k]

    cdef const ftc_outputs *_target(self, Py_ssize_t n) except NULL:
        """Where a step of ``n`` robots writes (checked: these hold ``n``)."""
        if self.n != n:
            raise ValueError(f"outputs must hold {n} robots, they hold {self.n}")
        return &self.o

    cdef void _write(self, Batch b, Assessor a, Py_ssize_t i, bint outcome) noexcept:
        # robot i's entries from the structs (a None: no estimate or features; outcome 0:
        # the outcome's entries left as they are)
        cdef const ftc_outcome *oc = b._outcome(i) if outcome else NULL
        cdef const ftc_ekf *f = NULL
        cdef const ftc_score *sc = NULL
        cdef const ftc_features *ft = NULL
        if a is not None:
            f, sc, ft = &a.c_ekf[i], &a.c_score[i], &a.c_features[i]
        ftc_write_outputs(&self.o, i, &b.stages.robots[i], &b.stages.packets[i],
                          &b.stages.tasks[i], oc, f, sc, ft)

    def fill(self, Batch batch, Assessor assessor=None, rows=None, bint outcome=True):
        """Write the entries of every robot (or of ``rows``, a 1-D int64 array) from
        ``batch``'s structs and ``assessor``'s (needed for the estimate and features); the
        outcome's only with ``outcome``."""
        self._target(batch.n)
        if assessor is not None and assessor.n != batch.n:
            raise ValueError(f"assessor must hold {batch.n} robots, it holds {assessor.n}")
        if assessor is None and (self.groups[FTC_GROUP_ESTIMATE]
                                 or self.groups[FTC_GROUP_FEATURES]):
            raise ValueError("the estimate's entries and the features need an assessor")
        if outcome and self.groups[FTC_GROUP_OUTCOME] and batch.stages.outcomes == NULL:
            raise ValueError("batch must be bound to outcomes")
        cdef Py_ssize_t i, k = 0
        cdef const int64_t *rw
        if rows is None:
            for i in range(self.n):
                self._write(batch, assessor, i, outcome)
        else:
            rw = _rows(rows, self.n, &k)
            for i in range(k):
                self._write(batch, assessor, rw[i], outcome)
        return self

    def __getitem__(self, str name):
        """The array of output ``name`` (``(N,)``, ``(N, width)``; the reward terms
        ``(5, N)``)."""
        a = self.arrays[self.schema.index[name]]
        if a is None:
            raise KeyError(f"{name!r}: its group was not allocated")
        return a

    def outcome(self):
        """``(rewards, terms, ends, terminated, truncated)``: ``terms`` a dict of ``(N,)``
        arrays by reward term (:meth:`reward_terms`), ``ends`` the end codes."""
        a = self.arrays
        return (a[FTC_OUT_REWARD], self.reward_terms(), a[FTC_OUT_END],
                a[FTC_OUT_TERMINATED], a[FTC_OUT_TRUNCATED])

    def reward_terms(self):
        """The reward terms, a dict of ``(N,)`` arrays (rows of ``self["reward_terms"]``) by
        name (the same dict at every call)."""
        if self._terms is None:
            terms = self.arrays[FTC_OUT_TERMS]
            self._terms = {name: terms[j] for j, name in enumerate(self.schema.term_names)}
        return self._terms

    def info(self, randomization, bint zero_terms=False):
        """The vector env's batched ``info`` (:func:`_info`): every entry an ``(N, ...)``
        array with its ``"_key"`` mask; ``reward_terms`` all zero with ``zero_terms`` or
        without the outcome group (a reset's)."""
        return _info(self, -1, randomization, zero_terms, self.groups[FTC_GROUP_ESTIMATE])

    def finish(self, randomization, Batch batch, Assessor assessor, tuple metric_names,
               tuple count_metrics):
        """The step's ``(info, ended)`` (this holds the outcome, the raw and the estimate
        groups): :meth:`info`, then, where an episode ended (``ended``, ``(N,)`` bool), the
        end entries (:func:`end_info`)."""
        self._target(batch.n)
        if not self.groups[FTC_GROUP_OUTCOME]:
            raise ValueError("finish needs the outcome group")
        cdef Py_ssize_t n = self.n, i, count = 0
        cdef cnp.ndarray ended = _new(1, n, 0, cnp.NPY_BOOL)
        cdef uint8_t *e = <uint8_t *>cnp.PyArray_DATA(ended)
        cdef const uint8_t *te = <const uint8_t *>self.o.data[FTC_OUT_TERMINATED]
        cdef const uint8_t *tr = <const uint8_t *>self.o.data[FTC_OUT_TRUNCATED]
        for i in range(n):
            e[i] = te[i] | tr[i]
            count += e[i]
        cdef dict info = self.info(randomization)
        if count:
            end_info(info, ended, self.arrays[FTC_OUT_END], batch, assessor, metric_names,
                     count_metrics, self.schema)
        return info, ended


cdef object _entry(Outputs o, int k, Py_ssize_t row):
    """Output ``k``'s array (``row`` -1), or robot ``row``'s value: a Python scalar for a
    scalar output, else a new ``(width,)`` array."""
    if row < 0:
        return o.arrays[k]
    cdef const ftc_output_info *t = &ftc_output_table[k]
    cdef Py_ssize_t size = _itemsize(t.kind)
    cdef const char *p = <const char *>o.o.data[k]
    if t.width == 0:
        p += row * size
        if t.kind == b'f':
            return (<const double *>p)[0]
        if t.kind == b'i':
            return (<const int64_t *>p)[0]
        if t.kind == b'b':
            return (<const uint8_t *>p)[0] != 0
        return (<const float *>p)[0]
    cdef cnp.npy_intp d = t.width
    cdef cnp.ndarray a = cnp.PyArray_SimpleNew(1, &d, _typenum(t.kind))
    memcpy(cnp.PyArray_DATA(a), p + row * t.width * size, t.width * size)
    return a


cdef object _reward_terms(Outputs o, Py_ssize_t row, bint zero):
    """``info["reward_terms"]``: a dict by term name of ``(N,)`` arrays (``row`` -1) or of
    robot ``row``'s floats; all zero with ``zero``."""
    cdef Py_ssize_t n = o.n
    cdef int j
    cdef const double *terms = <const double *>o.o.data[FTC_OUT_TERMS]
    cdef tuple names = o.schema.term_names
    cdef dict values
    if row >= 0:
        values = _PyDict_NewPresized(FTC_TERMS)
        for j in range(FTC_TERMS):
            values[<str>names[j]] = 0.0 if zero else terms[j * n + row]
        return values
    if not zero:
        return o.reward_terms()
    z = _new(2, FTC_TERMS, n, cnp.NPY_FLOAT64)
    memset(cnp.PyArray_DATA(z), 0, FTC_TERMS * n * sizeof(double))
    return {name: z[j] for j, name in enumerate(o.schema.term_names)}


cdef void _add_group(dict info, Outputs o, int group, Py_ssize_t row):
    cdef int k
    for k in range(FTC_OUTPUTS):
        if ftc_output_table[k].group == group:
            info[<str>o.schema.names[k]] = _entry(o, k, row)


cdef dict _info(Outputs o, Py_ssize_t row, object randomization, bint zero_terms,
                bint estimate):
    """The step's ``info``, the one builder of both envs, in this order: the raw env's
    entries, ``reward_terms`` (all zero with ``zero_terms`` or without the outcome group),
    ``randomization`` (when not None), the estimate's entries (with ``estimate``). With
    ``row`` -1 the vector env's: each entry an array over the robots, with a ``"_key"``
    mask (all true, one shared array); else robot ``row``'s (the single env's: Python
    scalars and new arrays)."""
    cdef dict info = _PyDict_NewPresized(FTC_OUTPUTS if row >= 0 else 2 * FTC_OUTPUTS)
    _add_group(info, o, FTC_GROUP_RAW, row)
    cdef bint zero = zero_terms or not o.groups[FTC_GROUP_OUTCOME]
    info["reward_terms"] = _reward_terms(o, row, zero)
    if randomization is not None:
        info["randomization"] = randomization
    if estimate:
        _add_group(info, o, FTC_GROUP_ESTIMATE, row)
    if row >= 0:
        return info
    cdef cnp.ndarray all_true = _new(1, o.n, 0, cnp.NPY_BOOL)
    memset(cnp.PyArray_DATA(all_true), 1, o.n)
    masks = o.schema.mask_keys
    for key in list(info):
        info[masks[key]] = all_true
    return info


cdef void _add_end(dict info, Schema schema, Py_ssize_t row, Py_ssize_t n,
                   const uint8_t *ended, const int64_t *ends, const ftc_outcome *oc):
    """The end entries of both envs: ``is_success`` (the episode reached the goal) and
    ``episode_end`` (``schema``'s end name). With ``row`` >= 0 robot ``row``'s, as Python
    values (the single env, whose episode ended); with ``row`` -1 arrays over the ``n``
    robots, each with its ``"_key"`` mask ``ended`` (the vector env; ``ends``: the end
    codes, read where ``ended``; False and "" elsewhere)."""
    if row >= 0:
        info["is_success"] = oc[row].goal_done != 0
        info["episode_end"] = schema.end_names[oc[row].end]
        return
    cdef Py_ssize_t i
    cdef cnp.ndarray success = _new(1, n, 0, cnp.NPY_BOOL)
    cdef uint8_t *su = <uint8_t *>cnp.PyArray_DATA(success)
    cdef cnp.ndarray codes = _new(1, n, 0, cnp.NPY_INTP)
    cdef cnp.npy_intp *co = <cnp.npy_intp *>cnp.PyArray_DATA(codes)
    cdef cnp.ndarray mask = _new(1, n, 0, cnp.NPY_BOOL)
    memcpy(cnp.PyArray_DATA(mask), ended, n)
    for i in range(n):
        su[i] = ended[i] and oc[i].goal_done > 0
        co[i] = ends[i] if ended[i] else 0
    info["is_success"] = success
    info["_is_success"] = mask
    info["episode_end"] = schema.end_name_array.take(codes)
    info["_episode_end"] = mask.copy()


cdef class Stepper:
    """The single env's control step in one call: its one robot through
    ``ftc_pipeline_step`` (the simulation; with a :class:`Pipeline` the paper's EKF,
    scoring and features too), then the observation and the ``info`` dict, built from the
    schema as the N = 1 view of the vector env's outputs (Python scalars, new arrays;
    ``ftc_gym.env.FTCMecanumEnv`` documents every entry).

    ``batch``: a :class:`Batch` of one robot bound to its readings and outcomes; ``dt``:
    the truth step (s); ``convert``: the env's check of an action that is not a ``(4,)``
    float32/float64 ndarray of native byte order (it raises ``ValueError`` or returns
    one). :attr:`needs_reset` is 1 until :meth:`started` and again after a step that ends
    the episode. :attr:`world`: ``info["randomization"]`` of the episode (a dict, copied
    into every info), or None.
    """

    cdef readonly Batch batch
    cdef readonly Outputs outputs
    cdef public bint needs_reset
    cdef public object world
    cdef public object convert

    def __init__(self, Schema schema, Batch batch, double dt, convert=None):
        if batch.n != 1:
            raise ValueError(f"batch must hold one robot, it holds {batch.n}")
        if batch.stages.readings == NULL or batch.stages.outcomes == NULL:
            raise ValueError("batch must be bound to readings and outcomes")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        self.batch = batch
        self.outputs = Outputs(schema, 1, dt, True, True, True, True)  # rewritten each step
        self.needs_reset = True
        self.world = None
        self.convert = convert

    def started(self):
        """A reset happened (the batch's robot started and was sensed, its outcome
        cleared): steps are accepted again."""
        self.needs_reset = False

    def reset_info(self):
        """The ``info`` of a reset: the robot's entries, the reward terms all zero."""
        self.outputs._write(self.batch, None, 0, False)
        return _info(self.outputs, 0, self._world(), True, False)

    cdef object _world(self):
        return None if self.world is None else dict(self.world)

    def step(self, action, Pipeline stages=None, bint features=False):
        """One control step: ``(observation, reward, terminated, truncated, info)``.

        With ``stages`` (a :class:`Pipeline` of this stepper's batch) the paper's EKF,
        scoring and features run in the same C call and ``info`` holds the estimate's
        entries; the observation is then the policy features (float32) with ``features``,
        else the raw readings. Raises :class:`~ftc_gym.errors.ResetNeeded` (before a
        reset and after the episode's end), ``convert``'s ``ValueError``,
        :class:`~ftc_gym.errors.NonFiniteAction` (nothing changed), or
        :class:`~ftc_gym.estimation.base.NonFiniteEstimate` (the step happened; the
        episode's end is recorded)."""
        if self.needs_reset:
            raise ResetNeeded("call reset() before step() (and after an episode ends)")
        cdef ftc_pipeline *pl = &self.batch.stages
        if stages is not None:
            if stages.batch is not self.batch:
                raise ValueError("stages must step this stepper's batch")
            pl = &stages.stages
        _take_actions(action, <double *>pl.actions, 1, 1, self.convert)
        cdef int64_t bad_estimate = _run(pl, &self.outputs.o)
        if bad_estimate >= 0:
            self._finish(None, {})
            raise stages.flt.non_finite(bad_estimate)
        cdef cnp.npy_intp d = FTC_READINGS
        cdef cnp.ndarray obs
        if features and stages is not None:
            obs = _entry(self.outputs, FTC_OUT_FEATURES, 0)
        else:
            obs = cnp.PyArray_SimpleNew(1, &d, cnp.NPY_FLOAT32)
            memcpy(cnp.PyArray_DATA(obs), pl.readings, FTC_READINGS * sizeof(float))
        info = _info(self.outputs, 0, self._world(), False, stages is not None)
        return self._finish(obs, info)

    cdef tuple _finish(self, object obs, dict info):
        """The step's 5-tuple from its outcome; the episode's end in ``info``."""
        cdef const ftc_outcome *o = self.batch.stages.outcomes
        if o.end:
            self.needs_reset = True
            _add_end(info, self.outputs.schema, 0, 1, NULL, NULL, o)
        return (obs, o.reward, o.terminated != 0, o.truncated != 0, info)


def estimate_info(Schema schema, dict info, Assessor assessor):
    """Add robot 0's estimate entries to ``info`` (the single env's, as :class:`Stepper`
    builds them): ``estimate`` (its heading wrapped) .. ``rejected_readings``, from
    ``assessor``'s arrays (any estimator's mean and covariance, scored)."""
    cdef Outputs o = Outputs(schema, 1, 0.0, False, False, True, False)
    ftc_write_outputs(&o.o, 0, NULL, NULL, NULL, NULL, assessor.c_ekf, assessor.c_score,
                      NULL)
    _add_group(info, o, FTC_GROUP_ESTIMATE, 0)


def features_array(Schema schema, Assessor assessor):
    """Every robot's policy features (``features["obs"]``) as a new ``(N, 16)`` float32
    array (the features output)."""
    cdef Outputs o = Outputs(schema, assessor.n, 0.0, False, False, False, True)
    cdef Py_ssize_t i
    for i in range(assessor.n):
        ftc_write_outputs(&o.o, i, NULL, NULL, NULL, NULL, NULL, NULL,
                          &assessor.c_features[i])
    return o.arrays[FTC_OUT_FEATURES]


def end_info(dict info, ended, ends, Batch batch, Assessor assessor, tuple metric_names,
             tuple count_metrics, Schema schema):
    """Add to the vector env's ``info`` the entries of the sub-envs whose episode ended
    (``ended``, ``(N,)`` bool; ``ends``, ``(N,)`` int64 end codes), each masked by
    ``ended``: with ``assessor``, ``localization`` (the episode metrics, :func:`summaries`,
    named ``metric_names``, int64 where ``count_metrics``), then ``is_success`` (the
    episode reached the goal: ``batch``'s outcomes) and ``episode_end`` (``schema``'s end
    names, "" elsewhere)."""
    cdef Py_ssize_t n = batch.n
    cdef const ftc_outcome *oc = batch.stages.outcomes
    if oc == NULL:
        raise ValueError("batch must be bound to outcomes")
    cdef const uint8_t *e = _mask(ended, "ended", n)
    cdef const int64_t *en = <const int64_t *>_numbers(ends, "ends", np.int64, (n,), False)
    if assessor is not None:
        info["localization"] = localization_info(assessor, ended, metric_names, count_metrics)
        info["_localization"] = ended.copy()
    _add_end(info, schema, -1, n, e, en, oc)


def localization_info(Assessor assessor, select, tuple metric_names, tuple count_metrics,
                      Py_ssize_t row=-1):
    """``info["localization"]`` of both envs: the episode metrics (:func:`summaries`) of
    the robots where ``select``, named ``metric_names`` (``count_metrics``: which are
    counts). With ``row`` >= 0 robot ``row``'s, as Python numbers (ints for the counts:
    the single env); with -1 an ``(N,)`` array each (int64 for the counts, zeros where
    not ``select``: the vector env)."""
    full = summaries(assessor, select)
    cdef Py_ssize_t j
    if row >= 0:
        vals = full[:, row].tolist()
        return {metric_names[j]: int(vals[j]) if count_metrics[j] else float(vals[j])
                for j in range(len(metric_names))}
    return {metric_names[j]: full[j].astype(np.int64) if count_metrics[j] else full[j]
            for j in range(len(metric_names))}


def score_series(steps, truth, score):
    """Score a series of filter states (``steps``: ``(T,)`` ``ftc_ekf``; rows marked bad
    skipped) against the truth (``(T, 6)`` float64) into ``score`` (``(1,)``
    ``ftc_score``, cleared first), and return its summary (``ftc_score_summary``: the
    metrics in ``metrics.METRIC_NAMES``' order, counts as floats) as a new array."""
    cdef Py_ssize_t T = _length(steps)
    cdef const ftc_ekf *st = <const ftc_ekf *>_structs(steps, "steps", "ftc_ekf", T, False)
    cdef const double *tr = <const double *>_numbers(truth, "truth", np.float64,
                                                     (T, FTC_STATE_DIM), False)
    cdef ftc_score *sc = <ftc_score *>_structs(score, "score", "ftc_score", 1, True)
    cdef cnp.ndarray out = np.zeros(FTC_SUMMARY_DIM)
    with nogil:
        ftc_score_series(st, tr, T, sc)
    ftc_score_summary(sc, <double *>cnp.PyArray_DATA(out))
    return out


def summaries(Assessor assessor, select):
    """The episode metrics (``ftc_score_summary``: ``metrics.METRIC_NAMES``' order, the
    counts as floats) of the robots where ``select`` (``(N,)`` bool), as a new ``(21, N)``
    float64 array, zeros in the other columns."""
    cdef Py_ssize_t n = assessor.n, i
    cdef int j
    cdef const uint8_t *sel = _mask(select, "select", n)
    cdef cnp.ndarray out = np.zeros((FTC_SUMMARY_DIM, n))
    cdef double *o = <double *>cnp.PyArray_DATA(out)
    cdef double v[FTC_SUMMARY_DIM]
    for i in range(n):
        if sel[i]:
            ftc_score_summary(&assessor.c_score[i], v)
            for j in range(FTC_SUMMARY_DIM):
                o[j * n + i] = v[j]
    return out
