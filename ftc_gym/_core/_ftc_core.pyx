# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False
"""The thin binding of the C core (``core.h``): struct layouts, checked entry points,
the fast paths (arrays checked once, then one C call per control step: :class:`Batch`,
:class:`Filter`, :class:`Assessor`, :class:`Pipeline`), and the Gymnasium return values
built here rather than in Python: the single env's (:class:`Stepper`) and the vector
env's arrays (:class:`Outputs`, written robot by robot by the kernel pass or from the
structs; :func:`outcome_arrays`, :func:`features_array`, :func:`summaries`).

Structs are numpy structured dtypes built from the offsets and sizes the C compiler
reports (:func:`layout`), so Python and C cannot disagree on a field. Units are the
paper's: inches, radians, seconds, rad/s.
"""

from cpython.pycapsule cimport PyCapsule_GetPointer
from cpython.object cimport PyTypeObject
from cpython.ref cimport Py_INCREF
from libc.stdint cimport int64_t, uint8_t, uint64_t, uintptr_t
from libc.string cimport memcpy, memset
from numpy.random cimport bitgen_t

import numpy as np

cimport numpy as cnp

cdef extern from "numpy/arrayobject.h":
    # (steals a reference to descr)
    object PyArray_NewFromDescr(PyTypeObject *subtype, cnp.dtype descr, int nd,
                                cnp.npy_intp *dims, cnp.npy_intp *strides, void *data,
                                int flags, object obj)

cnp.import_array()

cdef extern from "core.h" nogil:
    ctypedef struct ftc_params:
        int64_t n_images
        int64_t n_path_points
        int64_t substeps
    ctypedef struct ftc_image:
        pass
    ctypedef struct ftc_path_point:
        pass
    ctypedef struct ftc_robot:
        double state[6]
        double wheels[4]
        int64_t tick
    ctypedef struct ftc_packet:
        double encoders[3]
        double camera[3]
        int64_t camera_valid
        int64_t image
    ctypedef struct ftc_task:
        double progress
        double progress_delta
        double cross_track
        double distance_to_goal
        int64_t reached_goal
        int64_t off_field
    ctypedef struct ftc_filter_params:
        int64_t mode
        int64_t n_images
    ctypedef struct ftc_reward_params:
        int64_t goal_ends_episode
        int64_t off_field_ends_episode
        int64_t max_ticks
    ctypedef struct ftc_outcome:
        double reward
        double terms[5]
        int64_t reached
        int64_t off
        int64_t terminated
        int64_t truncated
        int64_t end
        int64_t goal_done
        int64_t off_done
    ctypedef struct ftc_ekf:
        double mean[6]
        double cov[6][6]
        double nis
        int64_t fused
        int64_t rejected
        int64_t bad
    ctypedef struct ftc_score:
        double error[6]
        double nees
    ctypedef struct ftc_feature_params:
        int64_t n_path_points
        double path_length
    ctypedef struct ftc_features:
        double obs[16]
    ctypedef struct ftc_outputs:
        int64_t n
        double dt
        double *reward
        double *terms
        int64_t *end
        uint8_t *terminated
        uint8_t *truncated
        double *state
        double *wheels
        uint8_t *visible
        int64_t *image
        double *time
        double *progress
        double *cross_track
        double *distance_to_goal
        double *estimate
        double *covariance_diag
        double *error
        double *nees
        double *nis
        uint8_t *fused
        int64_t *rejected
        float *features
    ctypedef struct ftc_field_info:
        const char *type_name
        const char *name
        size_t offset
        size_t size
        char kind
        int64_t shape[2]
    ctypedef struct ftc_type_info:
        const char *type_name
        size_t size
    const ftc_field_info ftc_fields[]
    const ftc_type_info ftc_types[]
    int64_t ftc_step(const ftc_params *p, const ftc_image *images,
                     const ftc_path_point *path, ftc_robot *robots, ftc_packet *packets,
                     ftc_task *tasks, const double *actions, int64_t n, int64_t threads)
    int64_t ftc_step_localize(const ftc_params *p, const ftc_image *images,
                              const ftc_path_point *path, ftc_robot *robots,
                              ftc_packet *packets, ftc_task *tasks, const double *actions,
                              const ftc_filter_params *fp, const ftc_image *filter_images,
                              const ftc_feature_params *tp, const ftc_path_point *feature_path,
                              ftc_ekf *ekf, ftc_score *score, ftc_features *feat,
                              const ftc_reward_params *rp, ftc_outcome *outcomes,
                              float *readings, const ftc_outputs *out, int64_t n,
                              int64_t threads, int64_t *first_bad_estimate)
    void ftc_readings(const ftc_packet *k, float *out)
    void ftc_write_outputs(const ftc_outputs *out, int64_t i, const ftc_robot *r,
                           const ftc_packet *k, const ftc_task *t, const ftc_outcome *oc,
                           const ftc_ekf *f, const ftc_score *s, const ftc_features *ft)
    void ftc_start(const ftc_params *p, ftc_robot *r, ftc_task *t, ftc_outcome *o,
                   const double *state, double progress, const uint64_t *words)
    void ftc_reset(const ftc_params *p, const ftc_image *images, const ftc_path_point *path,
                   ftc_robot *robots, ftc_packet *packets, ftc_task *tasks,
                   const uint8_t *select, int64_t n)
    int64_t ftc_camera_select(const ftc_params *p, const ftc_image *images, double x,
                              double y, double theta, double *d)
    int64_t ftc_project_on_path(const ftc_path_point *path, int64_t n, double px, double py,
                                double s_prev, double back, double ahead, double *s,
                                double *ct)
    int64_t ftc_filter_step(const ftc_filter_params *fp, const ftc_image *images,
                            const ftc_packet *packets, ftc_ekf *ekf, int64_t n,
                            int64_t threads)
    void ftc_filter_reset(const int64_t *rows, int64_t k, const double *mean0,
                          const double *cov0, ftc_ekf *ekf)
    void ftc_assess(const ftc_feature_params *tp, const ftc_path_point *path,
                    const ftc_ekf *ekf, const ftc_robot *truth, ftc_score *score,
                    ftc_features *feat, int64_t n, int64_t threads)
    void ftc_assess_reset(const ftc_feature_params *tp, const ftc_path_point *path,
                          const ftc_ekf *ekf, const int64_t *rows, int64_t k,
                          const double *progress0, ftc_score *score, ftc_features *feat)
    void ftc_outcomes(const ftc_reward_params *rp, const ftc_robot *robots,
                      const ftc_task *tasks, ftc_outcome *out, int64_t n)
    void ftc_score_summary(const ftc_score *s, double *out)
    double ftc_wrap_angle(double a)
    void ftc_draw_normals(ftc_robot *r, int64_t stream, double *out, int64_t n)

cdef extern from "ziggurat.h" nogil:
    const double ftc_zig_w[256]
    const int64_t ftc_zig_k[256]
    const double ftc_zig_f[257]
    const double FTC_ZIG_R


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


def ziggurat_tables():
    """The C ziggurat's ``(R, w, k, f)``: tail start, per-layer scale (256), thresholds
    (256, int64), curve values (257), for the test against :mod:`ftc_gym.noise`."""
    w = np.array([ftc_zig_w[i] for i in range(256)])
    k = np.array([ftc_zig_k[i] for i in range(256)], dtype=np.int64)
    f = np.array([ftc_zig_f[i] for i in range(257)])
    return float(FTC_ZIG_R), w, k, f


cdef uintptr_t _ptr(object a, str name, str type_name, object n, bint writable) except 0:
    """The data address of ``a``, a C-contiguous array of struct ``type_name``; ``n``: the
    required length (None: one struct, any shape of size 1)."""
    dt = DTYPES[type_name]
    if not isinstance(a, np.ndarray):
        raise TypeError(f"{name} must be a numpy array of dtype {type_name}, got {type(a)}")
    if a.dtype != dt:
        raise TypeError(f"{name} must have the dtype of {type_name} (ftc_gym.core), "
                        f"got {a.dtype}")
    if not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>a):
        raise ValueError(f"{name} must be C-contiguous")
    if writable and not cnp.PyArray_ISWRITEABLE(<cnp.ndarray>a):
        raise ValueError(f"{name} must be writeable")
    if n is None:
        if a.size != 1:
            raise ValueError(f"{name} must hold one {type_name}, got shape {a.shape}")
    elif a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    cdef uintptr_t p = <uintptr_t>cnp.PyArray_DATA(<cnp.ndarray>a)
    if p == 0:  # an empty array: any non-null address, never dereferenced
        p = <uintptr_t>&ftc_types[0]
    return p


cdef uintptr_t _plain_ptr(object a, str name, object dtype, tuple shape, bint writable) except 0:
    if not isinstance(a, np.ndarray) or a.dtype != dtype:
        raise TypeError(f"{name} must be a numpy array of dtype {np.dtype(dtype)}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>a):
        raise ValueError(f"{name} must be C-contiguous")
    if writable and not cnp.PyArray_ISWRITEABLE(<cnp.ndarray>a):
        raise ValueError(f"{name} must be writeable")
    cdef uintptr_t p = <uintptr_t>cnp.PyArray_DATA(<cnp.ndarray>a)
    if p == 0:
        p = <uintptr_t>&ftc_types[0]
    return p


cdef const ftc_params *_model(object params, object images, object path,
                              const ftc_image **im, const ftc_path_point **pp) except NULL:
    cdef const ftc_params *p = <const ftc_params *><uintptr_t>_ptr(
        params, "params", "ftc_params", None, False)
    if p.substeps < 1:
        raise ValueError(f"params.substeps must be >= 1 (truth steps per control step), "
                         f"got {p.substeps}")
    if p.n_path_points < 2:
        raise ValueError(f"params.n_path_points must be >= 2, got {p.n_path_points}")
    if p.n_images < 0:
        raise ValueError(f"params.n_images must be >= 0, got {p.n_images}")
    im[0] = <const ftc_image *><uintptr_t>_ptr(images, "images", "ftc_image", p.n_images,
                                              False)
    pp[0] = <const ftc_path_point *><uintptr_t>_ptr(path, "path", "ftc_path_point",
                                                   p.n_path_points, False)
    return p


def step(params, images, path, robots, packets, tasks, actions):
    """One control step of the N robots, in place (checked; see :class:`Batch` for the
    fast path). ``actions``: ``(N, 4)`` float64 wheel commands (fractions of the max wheel
    speed). Returns -1, or the first robot whose action is not finite (nothing changed)."""
    cdef const ftc_image *im
    cdef const ftc_path_point *pp
    cdef const ftc_params *p = _model(params, images, path, &im, &pp)
    n = robots.shape[0] if isinstance(robots, np.ndarray) and robots.ndim == 1 else -1
    cdef ftc_robot *r = <ftc_robot *>_ptr(robots, "robots", "ftc_robot", n, True)
    cdef ftc_packet *k = <ftc_packet *>_ptr(packets, "packets", "ftc_packet", n, True)
    cdef ftc_task *t = <ftc_task *>_ptr(tasks, "tasks", "ftc_task", n, True)
    cdef const double *a = <const double *>_plain_ptr(actions, "actions", np.float64,
                                                      (n, 4), False)
    cdef int64_t nn = n
    cdef int64_t res
    with nogil:
        res = ftc_step(p, im, pp, r, k, t, a, nn, 1)
    return res


def reset(params, images, path, robots, packets, tasks, select):
    """At a reset of the robots where ``select`` (``(N,)`` bool): their packets at the
    current true state (not moving) and their task state at the current progress."""
    cdef const ftc_image *im
    cdef const ftc_path_point *pp
    cdef const ftc_params *p = _model(params, images, path, &im, &pp)
    n = robots.shape[0] if isinstance(robots, np.ndarray) and robots.ndim == 1 else -1
    cdef ftc_robot *r = <ftc_robot *>_ptr(robots, "robots", "ftc_robot", n, True)
    cdef ftc_packet *k = <ftc_packet *>_ptr(packets, "packets", "ftc_packet", n, True)
    cdef ftc_task *t = <ftc_task *>_ptr(tasks, "tasks", "ftc_task", n, True)
    cdef const uint8_t *s = <const uint8_t *>_plain_ptr(select, "select", np.bool_, (n,),
                                                        False)
    cdef int64_t nn = n
    with nogil:
        ftc_reset(p, im, pp, r, k, t, s, nn)


def outcomes(reward_params, robots, tasks, out):
    """The outcome of each robot's last control step (``ftc_outcomes``; checked): from
    ``tasks`` (``(N,)`` ``ftc_task``) and ``robots``' ticks, into ``out`` (``(N,)``
    ``ftc_outcome``, whose episode flags carry over), with ``reward_params``."""
    n = robots.shape[0] if isinstance(robots, np.ndarray) and robots.ndim == 1 else -1
    cdef const ftc_reward_params *rp = <const ftc_reward_params *><uintptr_t>_ptr(
        reward_params, "reward_params", "ftc_reward_params", None, False)
    cdef const ftc_robot *r = <const ftc_robot *><uintptr_t>_ptr(robots, "robots",
                                                                "ftc_robot", n, False)
    cdef const ftc_task *t = <const ftc_task *><uintptr_t>_ptr(tasks, "tasks", "ftc_task",
                                                              n, False)
    cdef ftc_outcome *o = <ftc_outcome *>_ptr(out, "out", "ftc_outcome", n, True)
    ftc_outcomes(rp, r, t, o, n)


def camera_select(params, images, double x, double y, double theta):
    """``(image index, distance to its centre in in)`` seen from the pose ``(x, y, theta)``
    (in, in, rad); ``(-1, nan)`` when no image is in view."""
    cdef const ftc_params *p = <const ftc_params *><uintptr_t>_ptr(
        params, "params", "ftc_params", None, False)
    cdef const ftc_image *im = <const ftc_image *><uintptr_t>_ptr(
        images, "images", "ftc_image", p.n_images, False)
    cdef double d = float("nan")
    k = ftc_camera_select(p, im, x, y, theta, &d)
    return int(k), float(d)


def project_on_path(path, double px, double py, double s_prev, double back, double ahead):
    """``(s, cross_track, segment)`` of the path point nearest ``(px, py)`` (in) within the
    arc-length window ``[s_prev - back, s_prev + ahead]`` (in)."""
    n = path.shape[0] if isinstance(path, np.ndarray) and path.ndim == 1 else -1
    if n < 2:
        raise ValueError("path must be a 1-D array of at least 2 ftc_path_point")
    cdef const ftc_path_point *pp = <const ftc_path_point *><uintptr_t>_ptr(
        path, "path", "ftc_path_point", n, False)
    cdef double s = 0.0, ct = 0.0
    seg = ftc_project_on_path(pp, n, px, py, s_prev, back, ahead, &s, &ct)
    return float(s), float(ct), int(seg)


def wrap_angle(double a):
    """``a`` (rad) wrapped to (-pi, pi]."""
    return ftc_wrap_angle(a)


def draw_normals(robots, Py_ssize_t i, int64_t stream, Py_ssize_t n):
    """``n`` standard normals from stream ``stream`` (0 process, 1 encoder, 2 camera) of
    robot ``robots[i]``, advancing it."""
    m = robots.shape[0] if isinstance(robots, np.ndarray) and robots.ndim == 1 else -1
    cdef ftc_robot *r = <ftc_robot *>_ptr(robots, "robots", "ftc_robot", m, True)
    if not 0 <= i < m:
        raise IndexError(f"robot index {i} out of range for {m} robots")
    if not 0 <= stream < 3:
        raise ValueError(f"stream must be 0, 1 or 2, got {stream}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    out = np.empty(n)
    cdef double[::1] o = out
    if n:
        ftc_draw_normals(r + i, stream, &o[0], n)
    return out


cdef class Batch:
    """N robots' arrays, checked once, stepped by one C call (~tens of ns of overhead).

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
    cdef const ftc_params *_p
    cdef const ftc_image *_im
    cdef const ftc_path_point *_pp
    cdef ftc_robot *_r
    cdef ftc_packet *_k
    cdef ftc_task *_t
    cdef const double *_a
    cdef float *_o
    cdef const ftc_reward_params *_rp
    cdef ftc_outcome *_oc
    cdef readonly Py_ssize_t n
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, params, images, path, robots, packets, tasks, actions, readings=None,
                 reward_params=None, outcomes=None):
        self._p = _model(params, images, path, &self._im, &self._pp)
        n = robots.shape[0] if isinstance(robots, np.ndarray) and robots.ndim == 1 else -1
        self._r = <ftc_robot *>_ptr(robots, "robots", "ftc_robot", n, True)
        self._k = <ftc_packet *>_ptr(packets, "packets", "ftc_packet", n, True)
        self._t = <ftc_task *>_ptr(tasks, "tasks", "ftc_task", n, True)
        self._a = <const double *>_plain_ptr(actions, "actions", np.float64, (n, 4), False)
        self._o = NULL
        if readings is not None:
            self._o = <float *>_plain_ptr(readings, "readings", np.float32, (n, 7), True)
        if (reward_params is None) != (outcomes is None):
            raise ValueError("reward_params and outcomes go together (both or neither)")
        self._rp = NULL
        self._oc = NULL
        if outcomes is not None:
            self._rp = <const ftc_reward_params *><uintptr_t>_ptr(
                reward_params, "reward_params", "ftc_reward_params", None, False)
            self._oc = <ftc_outcome *>_ptr(outcomes, "outcomes", "ftc_outcome", n, True)
        self.readings = readings
        self.reward_params, self.outcomes = reward_params, outcomes
        self.n = n
        self.threads = 1
        self.params, self.images, self.path = params, images, path
        self.robots, self.packets, self.tasks, self.actions = robots, packets, tasks, actions

    def step(self):
        """One control step of all robots from :attr:`actions`; -1, or the first robot
        whose action is not finite (then nothing changed)."""
        cdef int64_t res
        with nogil:
            res = ftc_step(self._p, self._im, self._pp, self._r, self._k, self._t, self._a,
                           self.n, self.threads)
            if res < 0:
                self._after_step()
        return res

    cdef void _after_step(self) noexcept nogil:
        # what follows the kernels' step: the raw observation and the outcomes
        self._fill_readings()
        if self._oc != NULL:
            ftc_outcomes(self._rp, self._r, self._t, self._oc, self.n)

    cdef void _fill_readings(self) noexcept nogil:
        # the raw observation (RAW_OBS_NAMES): encoders, camera fix, valid, as float32
        cdef Py_ssize_t i
        if self._o == NULL:
            return
        for i in range(self.n):
            ftc_readings(&self._k[i], &self._o[7 * i])

    def start(self, Py_ssize_t i, state, double progress, rng_words):
        """Put robot ``i`` at the start of an episode (``ftc_start``): true ``state`` (a
        ``(6,)`` float64 array), at rest, its noise streams' states ``rng_words``
        (``(12,)`` uint64: process, encoder, camera), the world's noise model, its task
        state cleared at arc length ``progress`` (in) and, when bound, its outcome
        cleared."""
        if not 0 <= i < self.n:
            raise IndexError(f"robot index {i} out of range for {self.n} robots")
        cdef const double *st = <const double *>_plain_ptr(state, "state", np.float64, (6,),
                                                           False)
        cdef const uint64_t *w = <const uint64_t *>_plain_ptr(rng_words, "rng_words",
                                                              np.uint64, (12,), False)
        ftc_start(self._p, &self._r[i], &self._t[i], NULL if self._oc == NULL else
                  &self._oc[i], st, progress, w)

    def start_drawn(self, Py_ssize_t i, state, double progress, bit_generator):
        """:meth:`start` with the noise streams' states drawn from ``bit_generator`` (a
        numpy ``BitGenerator``, the env's ``np_random.bit_generator``): its next 12 raw
        outputs, as :meth:`ftc_gym.noise.NoiseStreams.reset_robot` draws them."""
        if not 0 <= i < self.n:
            raise IndexError(f"robot index {i} out of range for {self.n} robots")
        cdef const double *st = <const double *>_plain_ptr(state, "state", np.float64, (6,),
                                                           False)
        cdef uint64_t words[12]
        _draw_words(bit_generator, words)
        ftc_start(self._p, &self._r[i], &self._t[i], NULL if self._oc == NULL else
                  &self._oc[i], st, progress, words)

    def reset(self, select):
        """Packets and task state of the robots where ``select`` (``(N,)`` bool) at their
        current true state and progress (see :func:`reset`)."""
        cdef const uint8_t *s = <const uint8_t *>_plain_ptr(select, "select", np.bool_,
                                                            (self.n,), False)
        with nogil:
            ftc_reset(self._p, self._im, self._pp, self._r, self._k, self._t, s, self.n)
            self._fill_readings()


cdef const int64_t *_rows(object rows, Py_ssize_t n, Py_ssize_t *k) except NULL:
    """The data of ``rows``: a 1-D C-contiguous int64 array of robot indices in [0, n)."""
    if not isinstance(rows, np.ndarray) or rows.dtype != np.int64 or rows.ndim != 1:
        raise TypeError("rows must be a 1-D numpy int64 array of robot indices")
    if not rows.flags.c_contiguous:
        raise ValueError("rows must be C-contiguous")
    if rows.shape[0] and not (0 <= rows.min() and rows.max() < n):
        raise ValueError(f"rows must lie in [0, {n}), got {rows!r}")
    k[0] = rows.shape[0]
    cdef uintptr_t p = <uintptr_t>cnp.PyArray_DATA(<cnp.ndarray>rows)
    if p == 0:
        p = <uintptr_t>&ftc_types[0]
    return <const int64_t *>p


cdef class Filter:
    """The paper's EKF over N robots: one C call per control step (:meth:`step`) from the
    ``(N,)`` ``packets`` (``ftc_packet``), the filter's only input; ``ekf`` (``(N,)``
    ``ftc_ekf``) is updated in place. ``filter_params`` (``ftc_filter_params``) and
    ``images`` are its constants. All are checked once and referenced while this object
    lives; the params' counts must not change afterwards.
    """

    cdef readonly object filter_params, images, packets, ekf
    cdef const ftc_filter_params *_fp
    cdef const ftc_image *_im
    cdef const ftc_packet *_k
    cdef ftc_ekf *_f
    cdef readonly Py_ssize_t n
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, filter_params, images, packets, ekf):
        self._fp = <const ftc_filter_params *><uintptr_t>_ptr(
            filter_params, "filter_params", "ftc_filter_params", None, False)
        if not 0 <= self._fp.mode <= 3:
            raise ValueError(f"filter_params.mode must be 0-3 (model, odometry, "
                             f"model+odometry, model+odometry+camera), got {self._fp.mode}")
        if self._fp.n_images < 0:
            raise ValueError(f"filter_params.n_images must be >= 0, got {self._fp.n_images}")
        self._im = <const ftc_image *><uintptr_t>_ptr(images, "images", "ftc_image",
                                                     self._fp.n_images, False)
        n = packets.shape[0] if isinstance(packets, np.ndarray) and packets.ndim == 1 else -1
        self._k = <const ftc_packet *><uintptr_t>_ptr(packets, "packets", "ftc_packet", n,
                                                     False)
        self._f = <ftc_ekf *>_ptr(ekf, "ekf", "ftc_ekf", n, True)
        self.n = n
        self.threads = 1
        self.filter_params, self.images, self.packets, self.ekf = (filter_params, images,
                                                                   packets, ekf)

    def step(self):
        """One filter step of all robots from their packets; -1, or the first robot whose
        estimate became non-finite (its ``ekf["bad"]`` is 1)."""
        cdef int64_t res
        with nogil:
            res = ftc_filter_step(self._fp, self._im, self._k, self._f, self.n, self.threads)
        return res

    def reset(self, rows, mean0, cov0):
        """Start the filters of ``rows`` (int64 indices, ``(k,)``) at ``mean0`` (``(k, 6)``)
        with covariance ``cov0`` (``(k, 6, 6)``)."""
        cdef Py_ssize_t k = 0
        cdef const int64_t *r = _rows(rows, self.n, &k)
        cdef const double *m = <const double *>_plain_ptr(mean0, "mean0", np.float64, (k, 6),
                                                          False)
        cdef const double *c = <const double *>_plain_ptr(cov0, "cov0", np.float64,
                                                          (k, 6, 6), False)
        with nogil:
            ftc_filter_reset(r, k, m, c, self._f)


cdef class Assessor:
    """Scoring (error, NEES, NIS and the episode's accumulators: the only layer that sees
    truth and estimate) and the policy features of N robots, one C call per control step.

    ``ekf`` (``(N,)`` ``ftc_ekf``) holds the estimate to assess: the paper's filter's own
    array, or one a Python estimator's mean and covariance are copied into; ``robots``
    (``ftc_robot``) the truth. ``score`` and ``features`` are updated in place.
    """

    cdef readonly object feature_params, path, ekf, robots, score, features
    cdef const ftc_feature_params *_tp
    cdef const ftc_path_point *_pp
    cdef const ftc_ekf *_f
    cdef const ftc_robot *_r
    cdef ftc_score *_s
    cdef ftc_features *_ft
    cdef readonly Py_ssize_t n
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, feature_params, path, ekf, robots, score, features):
        self._tp = <const ftc_feature_params *><uintptr_t>_ptr(
            feature_params, "feature_params", "ftc_feature_params", None, False)
        if self._tp.n_path_points < 2:
            raise ValueError(f"feature_params.n_path_points must be >= 2, got "
                             f"{self._tp.n_path_points}")
        if not self._tp.path_length > 0.0:
            raise ValueError(f"feature_params.path_length must be > 0 (in), got "
                             f"{self._tp.path_length}")
        self._pp = <const ftc_path_point *><uintptr_t>_ptr(
            path, "path", "ftc_path_point", self._tp.n_path_points, False)
        n = ekf.shape[0] if isinstance(ekf, np.ndarray) and ekf.ndim == 1 else -1
        self._f = <const ftc_ekf *><uintptr_t>_ptr(ekf, "ekf", "ftc_ekf", n, False)
        self._r = <const ftc_robot *><uintptr_t>_ptr(robots, "robots", "ftc_robot", n, False)
        self._s = <ftc_score *>_ptr(score, "score", "ftc_score", n, True)
        self._ft = <ftc_features *>_ptr(features, "features", "ftc_features", n, True)
        self.n = n
        self.threads = 1
        self.feature_params, self.path, self.ekf, self.robots = (feature_params, path, ekf,
                                                                 robots)
        self.score, self.features = score, features

    def step(self):
        """Score and features of all robots whose ``ekf["bad"]`` is 0."""
        with nogil:
            ftc_assess(self._tp, self._pp, self._f, self._r, self._s, self._ft, self.n,
                       self.threads)

    def reset(self, rows, progress0):
        """Clear the score of ``rows`` (int64 indices, ``(k,)``) and start their features at
        ``progress0`` (``(k,)``, in) from the (just reset) estimate."""
        cdef Py_ssize_t k = 0
        cdef const int64_t *r = _rows(rows, self.n, &k)
        cdef const double *p = <const double *>_plain_ptr(progress0, "progress0", np.float64,
                                                          (k,), False)
        with nogil:
            ftc_assess_reset(self._tp, self._pp, self._f, r, k, p, self._s, self._ft)


# --- pure pursuit (pursuit.h) ------------------------------------------------------------

cdef extern from "pursuit.h" nogil:
    ctypedef struct ftc_pursuit_params:
        int64_t n_path_points
        int64_t segments_ahead
        int64_t wrap_heading
        int64_t reference_search
        double radius
        double max_wheel_speed
    ctypedef struct ftc_pursuit:
        int64_t segment
    void ftc_pursuit_step(const ftc_pursuit_params *p, const ftc_path_point *path,
                          const double *headings, const double *poses, ftc_pursuit *ctrl,
                          double *out, int64_t n)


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
    cdef const ftc_pursuit_params *_p
    cdef const ftc_path_point *_pp
    cdef const double *_h
    cdef ftc_pursuit *_c
    cdef const double *_x
    cdef double *_o
    cdef readonly Py_ssize_t n

    def __init__(self, params, path, headings, ctrl, poses, out):
        cdef const ftc_pursuit_params *p = <const ftc_pursuit_params *><uintptr_t>_ptr(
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
        self._pp = <const ftc_path_point *><uintptr_t>_ptr(path, "path", "ftc_path_point",
                                                          m, False)
        self._h = <const double *>_plain_ptr(headings, "headings", np.float64, (m,), False)
        n = ctrl.shape[0] if isinstance(ctrl, np.ndarray) and ctrl.ndim == 1 else -1
        self._c = <ftc_pursuit *>_ptr(ctrl, "ctrl", "ftc_pursuit", n, True)
        self._x = <const double *>_plain_ptr(poses, "poses", np.float64, (n, 3), False)
        self._o = <double *>_plain_ptr(out, "out", np.float64, (n, 4), True)
        self._p = p
        self.n = n
        self.params, self.path, self.headings = params, path, headings
        self.ctrl, self.poses, self.out = ctrl, poses, out

    def step(self):
        """Wheel commands :attr:`out` for :attr:`poses`, updating :attr:`ctrl`. Raises
        ValueError (and changes nothing) if a robot's ``segment`` is not a segment of the
        path."""
        cdef Py_ssize_t i
        cdef int64_t nseg = self._p.n_path_points - 1
        for i in range(self.n):
            if not 0 <= self._c[i].segment < nseg:
                raise ValueError(f"ctrl[{i}].segment must be in [0, {nseg}), got "
                                 f"{self._c[i].segment}")
        with nogil:
            ftc_pursuit_step(self._p, self._pp, self._h, self._x, self._c, self._o, self.n)


cdef int _draw_words(object bit_generator, uint64_t *words) except -1:
    """``words[0..12)`` <- the next 12 raw outputs of a numpy ``BitGenerator`` (as its
    ``random_raw(12)``, under its lock): a robot's three noise streams' states."""
    cdef bitgen_t *bg = <bitgen_t *>PyCapsule_GetPointer(bit_generator.capsule,
                                                        "BitGenerator")
    cdef int j
    with bit_generator.lock:
        for j in range(12):
            words[j] = bg.next_raw(bg.state)
    return 0


cdef class Outputs:
    """New arrays for one step's return of N robots (the vector env's), filled robot by
    robot by the C step while it runs (:meth:`Pipeline.step`) or afterwards from the
    structs (:meth:`fill`), both by ``ftc_write_outputs``. Groups: ``outcome`` (rewards,
    reward terms, end codes, terminated, truncated), ``raw`` (the raw env's ``info``
    entries), ``estimate`` (the estimate's ``info`` entries), ``features`` (the policy
    features, float32 ``(N, 16)``); ``dt``: the truth step (s) of ``info["time"]``.
    """

    cdef ftc_outputs o
    cdef readonly Py_ssize_t n
    cdef readonly object rewards, terms, ends, flags, state, wheels, visible, image, scal
    cdef readonly object estimate, diag, error, ns, fused, rejected, features
    cdef object _terms

    def __init__(self, Py_ssize_t n, double dt, bint outcome=True, bint raw=True,
                 bint estimate=True, bint features=False):
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        memset(&self.o, 0, sizeof(self.o))
        self.n = n
        self.o.n = n
        self.o.dt = dt
        if outcome:
            self.rewards = _new_lines(1, n, 0, cnp.NPY_FLOAT64)
            self.terms = _new_lines(2, 5, n, cnp.NPY_FLOAT64)
            self.ends = _new_lines(1, n, 0, cnp.NPY_INT64)
            self.flags = _new_lines(2, 2, n, cnp.NPY_BOOL)
            self.o.reward = <double *>cnp.PyArray_DATA(self.rewards)
            self.o.terms = <double *>cnp.PyArray_DATA(self.terms)
            self.o.end = <int64_t *>cnp.PyArray_DATA(self.ends)
            self.o.terminated = <uint8_t *>cnp.PyArray_DATA(self.flags)
            self.o.truncated = self.o.terminated + n
        if raw:
            self.state = _new_lines(2, n, 6, cnp.NPY_FLOAT64)
            self.wheels = _new_lines(2, n, 4, cnp.NPY_FLOAT64)
            self.visible = _new_lines(1, n, 0, cnp.NPY_BOOL)
            self.image = _new_lines(1, n, 0, cnp.NPY_INT64)
            self.scal = _new_lines(2, 4, n, cnp.NPY_FLOAT64)  # time, progress, ct, goal distance
            self.o.state = <double *>cnp.PyArray_DATA(self.state)
            self.o.wheels = <double *>cnp.PyArray_DATA(self.wheels)
            self.o.visible = <uint8_t *>cnp.PyArray_DATA(self.visible)
            self.o.image = <int64_t *>cnp.PyArray_DATA(self.image)
            self.o.time = <double *>cnp.PyArray_DATA(self.scal)
            self.o.progress = self.o.time + n
            self.o.cross_track = self.o.time + 2 * n
            self.o.distance_to_goal = self.o.time + 3 * n
        if estimate:
            self.estimate = _new_lines(2, n, 6, cnp.NPY_FLOAT64)
            self.diag = _new_lines(2, n, 6, cnp.NPY_FLOAT64)
            self.error = _new_lines(2, n, 6, cnp.NPY_FLOAT64)
            self.ns = _new_lines(2, 2, n, cnp.NPY_FLOAT64)  # nees, nis
            self.fused = _new_lines(1, n, 0, cnp.NPY_BOOL)
            self.rejected = _new_lines(1, n, 0, cnp.NPY_INT64)
            self.o.estimate = <double *>cnp.PyArray_DATA(self.estimate)
            self.o.covariance_diag = <double *>cnp.PyArray_DATA(self.diag)
            self.o.error = <double *>cnp.PyArray_DATA(self.error)
            self.o.nees = <double *>cnp.PyArray_DATA(self.ns)
            self.o.nis = self.o.nees + n
            self.o.fused = <uint8_t *>cnp.PyArray_DATA(self.fused)
            self.o.rejected = <int64_t *>cnp.PyArray_DATA(self.rejected)
        if features:
            self.features = _new_lines(2, n, 16, cnp.NPY_FLOAT32)
            self.o.features = <float *>cnp.PyArray_DATA(self.features)

    cdef int _check(self, Py_ssize_t n) except -1:
        if self.n != n:
            raise ValueError(f"outputs must hold {n} robots, they hold {self.n}")
        return 0

    cdef void _write(self, Batch b, Assessor a, Py_ssize_t i) noexcept:
        # robot i's entries from the structs (a None: no estimate or features)
        cdef const ftc_outcome *oc = NULL
        cdef const ftc_ekf *f = NULL
        cdef const ftc_score *sc = NULL
        cdef const ftc_features *ft = NULL
        if b._oc != NULL:
            oc = &b._oc[i]
        if a is not None:
            f, sc, ft = &a._f[i], &a._s[i], &a._ft[i]
        ftc_write_outputs(&self.o, i, &b._r[i], &b._k[i], &b._t[i], oc, f, sc, ft)

    def fill(self, Batch batch, Assessor assessor=None, rows=None):
        """Write the entries of every robot (or of ``rows``, a 1-D int64 array) from
        ``batch``'s structs and ``assessor``'s (needed for the estimate and features).
        """
        self._check(batch.n)
        if assessor is not None and assessor.n != batch.n:
            raise ValueError(f"assessor must hold {batch.n} robots, it holds {assessor.n}")
        if assessor is None and (self.o.estimate != NULL or self.o.features != NULL):
            raise ValueError("the estimate's entries and the features need an assessor")
        if self.o.reward != NULL and batch._oc == NULL:
            raise ValueError("batch must be bound to outcomes")
        cdef Py_ssize_t i, k = 0
        cdef const int64_t *rw
        if rows is None:
            for i in range(self.n):
                self._write(batch, assessor, i)
        else:
            rw = _rows(rows, self.n, &k)
            for i in range(k):
                self._write(batch, assessor, rw[i])
        return self

    def outcome(self):
        """``(rewards, terms, ends, terminated, truncated)``: ``terms`` a dict of ``(N,)``
        arrays by :data:`REWARD_TERMS` (:meth:`reward_terms`), ``ends`` the end codes
        (:data:`END_NAMES`)."""
        return self.rewards, self.reward_terms(), self.ends, self.flags[0], self.flags[1]

    def reward_terms(self):
        """The reward terms, a dict of ``(N,)`` arrays by :data:`REWARD_TERMS` (the same
        dict at every call)."""
        if self._terms is None:
            self._terms = {name: self.terms[j] for j, name in enumerate(REWARD_TERMS)}
        return self._terms

    def raw_info(self):
        """The raw env's ``info`` entries (``state`` .. ``distance_to_goal``), a dict."""
        return {"state": self.state, "wheel_speeds": self.wheels,
                "camera_visible": self.visible, "camera_image": self.image,
                "time": self.scal[0], "progress": self.scal[1], "cross_track": self.scal[2],
                "distance_to_goal": self.scal[3]}

    def estimate_info(self):
        """The estimate's ``info`` entries (``estimate`` .. ``rejected_readings``), a dict.
        """
        return {"estimate": self.estimate, "covariance_diag": self.diag, "error": self.error,
                "nees": self.ns[0], "nis": self.ns[1], "camera_fused": self.fused,
                "rejected_readings": self.rejected}

    def finish(self, randomization, Batch batch, Assessor assessor, tuple metric_names,
               tuple count_metrics):
        """The fused step's ``(info, ended)`` (this holds the outcome, the raw and the
        estimate groups): :meth:`info` with the step's reward terms, then, where an
        episode ended (``ended``, (N,) bool), the end entries (:func:`end_info`)."""
        self._check(batch.n)
        if self.o.reward == NULL:
            raise ValueError("finish needs the outcome group")
        cdef Py_ssize_t n = self.n, i, count = 0
        cdef cnp.ndarray ended = _new(1, n, 0, cnp.NPY_BOOL)
        cdef uint8_t *e = <uint8_t *>cnp.PyArray_DATA(ended)
        for i in range(n):
            e[i] = self.o.terminated[i] | self.o.truncated[i]
            count += e[i]
        cdef dict info = self.info(self.reward_terms(), randomization)
        if count:
            end_info(info, ended, self.ends, batch, assessor, metric_names, count_metrics)
        return info, ended

    def info(self, terms, randomization):
        """The vector env's batched ``info``: the raw env's entries, ``reward_terms``
        (``terms``, a dict of ``(N,)`` arrays; None: all zero, as at a reset), then
        ``randomization`` (a dict, when not None), then the estimate's entries (when this
        holds them), and for each a ``"_key"`` mask, all true (one shared array)."""
        cdef Py_ssize_t n = self.n
        cdef dict info = self.raw_info()
        if terms is None:
            z = _new(2, 5, n, cnp.NPY_FLOAT64)
            memset(cnp.PyArray_DATA(z), 0, 5 * n * sizeof(double))
            terms = {name: z[j] for j, name in enumerate(REWARD_TERMS)}
        info["reward_terms"] = terms
        if randomization is not None:
            info["randomization"] = randomization
        if self.estimate is not None:
            info.update(self.estimate_info())
        cdef cnp.ndarray all_true = _new(1, n, 0, cnp.NPY_BOOL)
        memset(cnp.PyArray_DATA(all_true), 1, n)
        for key in list(info):
            info[_MASK_KEYS.get(key) or "_" + key] = all_true
        return info


cdef int _diagonal(object variance, double *cov) except -1:
    """``cov`` (6 x 6, row-major) <- the diagonal matrix of ``variance`` (``(6,)``)."""
    cdef const double *v = <const double *>_plain_ptr(variance, "initial_variance",
                                                      np.float64, (6,), False)
    cdef int j
    memset(cov, 0, 36 * sizeof(double))
    for j in range(6):
        cov[7 * j] = v[j]
    return 0


cdef class Pipeline:
    """The whole control step of N robots with the paper's EKF in one C call: the
    simulation of ``batch``, the filter step of ``flt`` and the scoring and features of
    ``assessor``, robot by robot in one pass (one parallel region with threads). The three
    must be bound to each other's arrays (the filter reads the batch's packets, the
    assessor the filter's ``ekf`` and the batch's robots). The numbers equal those of the
    three separate steps.
    """

    cdef readonly Batch batch
    cdef readonly Filter flt
    cdef readonly Assessor assessor
    #: OpenMP threads of :meth:`step` (1: none); results do not depend on it
    cdef public int threads

    def __init__(self, Batch batch, Filter flt, Assessor assessor):
        if flt._k != batch._k or flt.n != batch.n:
            raise ValueError("flt must read batch's packets")
        if assessor._f != flt._f or assessor._r != batch._r:
            raise ValueError("assessor must read flt's ekf array and batch's robots")
        self.batch, self.flt, self.assessor = batch, flt, assessor
        self.threads = 1

    def reset(self, select, initial_variance):
        """Start the robots where ``select`` (``(N,)`` bool): the filter at each robot's
        true state with ``initial_variance`` (``(6,)``) on its covariance's diagonal, the
        score cleared and the features from the task's progress (the filter's and the
        assessor's resets with those arguments, in one call)."""
        cdef Batch b = self.batch
        cdef Py_ssize_t n = b.n, i
        cdef const uint8_t *sel = <const uint8_t *>_plain_ptr(select, "select", np.bool_,
                                                              (n,), False)
        cdef double cov[36]
        _diagonal(initial_variance, cov)
        for i in range(n):
            if sel[i]:
                self._start_row(i, cov)

    cdef void _start_row(self, int64_t i, const double *cov) noexcept:
        # robot i's filter at its true state with covariance cov (36), its score cleared,
        # its features from the task's progress
        cdef Assessor a = self.assessor
        ftc_filter_reset(&i, 1, self.batch._r[i].state, cov, self.flt._f)
        ftc_assess_reset(a._tp, a._pp, a._f, &i, 1, &self.batch._t[i].progress, a._s, a._ft)

    def step(self, Outputs outputs=None):
        """One control step from ``batch.actions``: ``(bad_action, bad_estimate)``, each -1
        or the first robot concerned (a non-finite action: nothing changed). The batch's
        readings and outcomes are written in the same pass and, with ``outputs`` (for this
        batch's N robots), each robot's share of the env's return."""
        return self._step(outputs)

    cdef tuple _step(self, Outputs outputs):
        cdef Batch b = self.batch
        cdef Filter f = self.flt
        cdef Assessor a = self.assessor
        cdef int64_t bad_est = -1
        cdef int64_t res
        cdef const ftc_outputs *out = NULL
        if outputs is not None:
            outputs._check(b.n)
            out = &outputs.o
        with nogil:
            res = ftc_step_localize(b._p, b._im, b._pp, b._r, b._k, b._t, b._a, f._fp, f._im,
                                    a._tp, a._pp, <ftc_ekf *>a._f, a._s, a._ft, b._rp, b._oc,
                                    b._o, out, b.n, self.threads, &bad_est)
        return res, bad_est

    def step_actions(self, actions, pending, Outputs outputs):
        """:meth:`step` from ``actions`` (an ``(N, 4)`` C-contiguous float32 or float64
        ndarray, copied into ``batch.actions`` with the rows where ``pending`` (``(N,)``
        bool, or None) set to 0): ``(bad_action, bad_estimate, pending_count)``;
        ``(-2, -1, 0)`` when ``actions`` is not such an array (then nothing changed:
        convert it and call again)."""
        cdef Batch b = self.batch
        cdef Py_ssize_t n = b.n, i
        cdef int j
        cdef double *dst = <double *>b._a
        cdef const float *src32
        if (not isinstance(actions, cnp.ndarray) or cnp.PyArray_NDIM(<cnp.ndarray>actions) != 2
                or cnp.PyArray_DIMS(<cnp.ndarray>actions)[0] != n
                or cnp.PyArray_DIMS(<cnp.ndarray>actions)[1] != 4
                or not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>actions)
                or not cnp.PyArray_ISNOTSWAPPED(<cnp.ndarray>actions)):
            return -2, -1, 0
        cdef int typ = cnp.PyArray_TYPE(<cnp.ndarray>actions)
        cdef const uint8_t *pend = NULL
        if pending is not None:
            pend = <const uint8_t *>_plain_ptr(pending, "pending", np.bool_, (n,), False)
        if typ == cnp.NPY_FLOAT32:
            src32 = <const float *>cnp.PyArray_DATA(<cnp.ndarray>actions)
            for i in range(4 * n):
                dst[i] = src32[i]
        elif typ == cnp.NPY_FLOAT64:
            memcpy(dst, cnp.PyArray_DATA(<cnp.ndarray>actions), 4 * n * sizeof(double))
        else:
            return -2, -1, 0
        cdef Py_ssize_t count = 0
        if pend != NULL:
            for i in range(n):
                if pend[i]:
                    count += 1
                    for j in range(4):
                        dst[4 * i + j] = 0.0
        bad, bad_est = self._step(outputs)
        return bad, bad_est, count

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
        cdef Assessor a = self.assessor
        cdef Py_ssize_t n = b.n
        cdef const uint8_t *sel = <const uint8_t *>_plain_ptr(select, "select", np.bool_,
                                                              (n,), False)
        if len(generators) != n:
            raise ValueError(f"generators must hold one per robot ({n}), got "
                             f"{len(generators)}")
        cdef const double *st = <const double *>_plain_ptr(start, "start", np.float64, (6,),
                                                           False)
        cdef double cov[36]
        _diagonal(initial_variance, cov)
        if outputs is not None:
            outputs._check(n)
        cdef uint64_t words[12]
        cdef int64_t i
        for i in range(n):
            if sel[i]:
                _draw_words(generators[i].bit_generator, words)
                ftc_start(b._p, &b._r[i], &b._t[i], NULL if b._oc == NULL else &b._oc[i],
                          st, progress, words)
        ftc_reset(b._p, b._im, b._pp, b._r, b._k, b._t, sel, n)  # sensed, task state
        for i in range(n):
            if sel[i]:
                if b._o != NULL:
                    ftc_readings(&b._k[i], &b._o[7 * i])
                self._start_row(i, cov)
                if outputs is not None:
                    outputs._write(b, a, i)


# --- the single env's step, built here (a batch of one robot) ------------------------------

#: The reward terms of ``info["reward_terms"]``, in ``ftc_outcome.terms``' order.
REWARD_TERMS = ("progress", "cross_track", "time", "goal", "off_field")
#: ``info["episode_end"]`` by ``ftc_outcome.end`` (enum ftc_end; "" for an episode that runs on).
END_NAMES = ("", "goal", "off_field", "time_limit")
_END_NAME_ARRAY = np.array(END_NAMES, dtype=object)
#: the vector env's ``"_key"`` mask names of its ``info`` keys (made once)
_MASK_KEYS = {k: "_" + k for k in (
    "state", "wheel_speeds", "camera_visible", "camera_image", "time", "progress",
    "cross_track", "distance_to_goal", "reward_terms", "randomization", "estimate",
    "covariance_diag", "error", "nees", "nis", "camera_fused", "rejected_readings")}

cdef double _PI = 3.141592653589793


cdef inline cnp.ndarray _vec(const double *src, Py_ssize_t n):
    """A new float64 array of ``src[0..n)``."""
    cdef cnp.npy_intp d = n
    cdef cnp.ndarray a = cnp.PyArray_SimpleNew(1, &d, cnp.NPY_FLOAT64)
    memcpy(cnp.PyArray_DATA(a), src, n * sizeof(double))
    return a


cdef inline cnp.ndarray _vec_wrapped(const double *src):
    """A new float64 array of the 6-state ``src``, its heading wrapped to (-pi, pi]."""
    cdef cnp.ndarray a = _vec(src, 6)
    cdef double *d = <double *>cnp.PyArray_DATA(a)
    if not (-_PI < d[2] <= _PI):
        d[2] = ftc_wrap_angle(d[2])
    return a


cdef inline cnp.ndarray _floats32(const double *src, Py_ssize_t n):
    """A new float32 array of ``src[0..n)`` (each rounded to nearest)."""
    cdef cnp.npy_intp d = n
    cdef cnp.ndarray a = cnp.PyArray_SimpleNew(1, &d, cnp.NPY_FLOAT32)
    cdef float *o = <float *>cnp.PyArray_DATA(a)
    cdef Py_ssize_t j
    for j in range(n):
        o[j] = <float>src[j]
    return a


cdef class Stepper:
    """The single env's control step in one call: its one robot's C step (with a
    :class:`Pipeline`, the estimator, scoring and features too), the outcome (reward terms
    and termination, ``ftc_outcomes``), the observation and the ``info`` dict, built here
    rather than in Python (``ftc_gym.env.FTCMecanumEnv`` documents every entry).

    ``batch``: a :class:`Batch` of one robot bound to its readings and outcomes; ``dt``:
    the truth step (s). :attr:`needs_reset` is 1 until :meth:`started` and again after a
    step that ends the episode. :attr:`world`: ``info["randomization"]`` of the episode
    (a dict, copied into every info), or None.
    """

    cdef readonly Batch batch
    cdef readonly double dt
    cdef public bint needs_reset
    cdef public object world

    def __init__(self, Batch batch, double dt):
        if batch.n != 1:
            raise ValueError(f"batch must hold one robot, it holds {batch.n}")
        if batch._o == NULL or batch._oc == NULL:
            raise ValueError("batch must be bound to readings and outcomes")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        self.batch = batch
        self.dt = dt
        self.needs_reset = True
        self.world = None

    cdef int _load(self, object action) except -1:
        """Copy ``action`` (a ``(4,)`` C-contiguous float32/float64 ndarray) into the
        batch's actions: 1, or 0 when it is anything else (nothing copied)."""
        cdef double *a = <double *>self.batch._a
        cdef cnp.ndarray arr
        cdef int typ, j
        if not isinstance(action, cnp.ndarray):
            return 0
        arr = <cnp.ndarray>action
        if (cnp.PyArray_NDIM(arr) != 1 or cnp.PyArray_DIMS(arr)[0] != 4
                or not cnp.PyArray_IS_C_CONTIGUOUS(arr) or not cnp.PyArray_ISNOTSWAPPED(arr)):
            return 0
        typ = cnp.PyArray_TYPE(arr)
        if typ == cnp.NPY_FLOAT32:
            for j in range(4):
                a[j] = (<const float *>cnp.PyArray_DATA(arr))[j]
        elif typ == cnp.NPY_FLOAT64:
            for j in range(4):
                a[j] = (<const double *>cnp.PyArray_DATA(arr))[j]
        else:
            return 0
        return 1

    def started(self):
        """A reset happened (the batch's robot started and was sensed, its outcome
        cleared): steps are accepted again."""
        self.needs_reset = False

    def reset_info(self):
        """The ``info`` of a reset: the robot's entries, the reward terms all zero."""
        return self._info(NULL)

    cdef dict _info(self, const double *terms):
        cdef const ftc_robot *r = self.batch._r
        cdef const ftc_task *t = self.batch._t
        cdef int64_t k = self.batch._k.image
        cdef dict rt = {}
        cdef int j
        for j in range(5):  # the terms in REWARD_TERMS' (ftc_outcome.terms') order
            rt[<str>REWARD_TERMS[j]] = 0.0 if terms == NULL else terms[j]
        cdef dict info = {
            "state": _vec_wrapped(r.state),
            "wheel_speeds": _vec(r.wheels, 4),
            "camera_visible": k >= 0,
            "camera_image": k,
            "time": r.tick * self.dt,
            "progress": t.progress,
            "cross_track": t.cross_track,
            "distance_to_goal": t.distance_to_goal,
            "reward_terms": rt,
        }
        if self.world is not None:
            info["randomization"] = dict(self.world)
        return info

    cdef tuple _finish(self, object obs, dict info):
        """The step's 5-tuple from its outcome; the episode's end in ``info``."""
        cdef const ftc_outcome *o = self.batch._oc
        if o.end:
            self.needs_reset = True
            info["is_success"] = o.goal_done != 0
            info["episode_end"] = END_NAMES[o.end]
        return (obs, o.reward, o.terminated != 0, o.truncated != 0, info)

    def step(self, action):
        """One control step of the raw env: ``(observation, reward, terminated, truncated,
        info)``; -1 when ``action`` is not a ``(4,)`` float32/float64 ndarray, -2 when an
        entry is not finite, -3 when a reset is needed (then nothing changed)."""
        cdef Batch b = self.batch
        if self.needs_reset:
            return -3
        if not self._load(action):
            return -1
        if ftc_step(b._p, b._im, b._pp, b._r, b._k, b._t, b._a, 1, 1) >= 0:
            return -2
        b._after_step()
        cdef cnp.npy_intp d = 7
        cdef cnp.ndarray obs = cnp.PyArray_SimpleNew(1, &d, cnp.NPY_FLOAT32)
        memcpy(cnp.PyArray_DATA(obs), b._o, 7 * sizeof(float))
        return self._finish(obs, self._info(b._oc.terms))

    def step_localized(self, action, Pipeline pipe, bint features):
        """One control step with ``pipe`` (bound to this stepper's batch): the robot's
        simulation, the paper's EKF, scoring and features in one C call, then the raw
        env's and the estimate's ``info`` entries (:meth:`estimate_info`). The
        observation is the policy features (float32) with ``features``, else the raw
        readings. Returns the 5-tuple, or -1 / -2 / -3 as :meth:`step`, or -4 when the
        estimate became non-finite (the step happened; the episode's end is recorded)."""
        cdef Batch b = self.batch
        if pipe.batch is not b:
            raise ValueError("pipe must step this stepper's batch")
        if self.needs_reset:
            return -3
        if not self._load(action):
            return -1
        cdef Filter f = pipe.flt
        cdef Assessor a = pipe.assessor
        cdef int64_t bad_est = -1
        if ftc_step_localize(b._p, b._im, b._pp, b._r, b._k, b._t, b._a, f._fp, f._im,
                             a._tp, a._pp, <ftc_ekf *>a._f, a._s, a._ft, b._rp, b._oc, b._o,
                             NULL, 1, 1, &bad_est) >= 0:
            return -2
        cdef cnp.npy_intp d = 7
        cdef cnp.ndarray obs
        if bad_est >= 0:
            self._finish(None, {})
            return -4
        if features:
            obs = _floats32(a._ft.obs, 16)
        else:
            obs = cnp.PyArray_SimpleNew(1, &d, cnp.NPY_FLOAT32)
            memcpy(cnp.PyArray_DATA(obs), b._o, 7 * sizeof(float))
        cdef dict info = self._info(b._oc.terms)
        _estimate_info(info, a)
        return self._finish(obs, info)


cdef void _estimate_info(dict info, Assessor a):
    cdef const ftc_ekf *f = a._f
    cdef double diag[6]
    cdef int j
    for j in range(6):
        diag[j] = f.cov[j][j]
    info["estimate"] = _vec_wrapped(f.mean)
    info["covariance_diag"] = _vec(diag, 6)
    info["error"] = _vec(a._s.error, 6)
    info["nees"] = a._s.nees
    info["nis"] = f.nis
    info["camera_fused"] = f.fused > 0
    info["rejected_readings"] = f.rejected


def estimate_info(dict info, Assessor assessor):
    """Add robot 0's estimate entries to ``info``: ``estimate`` (its heading wrapped),
    ``covariance_diag``, ``error`` (estimate minus truth), ``nees``, ``nis``,
    ``camera_fused``, ``rejected_readings``, from ``assessor``'s arrays (any estimator's
    mean and covariance, scored)."""
    _estimate_info(info, assessor)


def features_obs(Assessor assessor):
    """Robot 0's policy features (``features["obs"]``) as a new float32 array."""
    return _floats32(assessor._ft.obs, 16)


# --- the vector env's arrays, built here (N robots, one pass each) -------------------------

cdef inline cnp.ndarray _new(int nd, Py_ssize_t n, Py_ssize_t m, int typ):
    cdef cnp.npy_intp d[2]
    d[0] = n
    d[1] = m
    return cnp.PyArray_SimpleNew(nd, d, typ)


cdef cnp.ndarray _new_lines(int nd, Py_ssize_t n, Py_ssize_t m, int typ):
    """As :func:`_new`, its data starting on a 64-byte cache line (its own buffer, the
    array's base): threads writing neighbouring robots' chunks share no line at a chunk
    boundary of whole lines."""
    cdef cnp.npy_intp d[2]
    d[0] = n
    d[1] = m
    cdef cnp.dtype descr = cnp.PyArray_DescrFromType(typ)
    cdef cnp.npy_intp size = descr.itemsize * n * (m if nd == 2 else 1) + 64
    cdef cnp.ndarray buf = cnp.PyArray_SimpleNew(1, &size, cnp.NPY_UINT8)
    cdef uintptr_t p = (<uintptr_t>cnp.PyArray_DATA(buf) + 63) & ~(<uintptr_t>63)
    Py_INCREF(descr)  # PyArray_NewFromDescr steals it
    cdef cnp.ndarray a = PyArray_NewFromDescr(<PyTypeObject *>np.ndarray, descr, nd, d,
                                              NULL, <void *>p, cnp.NPY_ARRAY_CARRAY, None)
    cnp.set_array_base(a, buf)
    return a


def outcome_arrays(Batch batch):
    """The batch's outcomes as new arrays: ``(rewards, terms, ends, terminated,
    truncated)``: ``(N,)`` float64 rewards, ``terms`` a dict of ``(N,)`` float64 per
    :data:`REWARD_TERMS`, ``(N,)`` int64 ``end`` codes (:data:`END_NAMES`), the two
    ``(N,)`` bool flags (:class:`Outputs`, from the structs)."""
    if batch._oc == NULL:
        raise ValueError("batch must be bound to outcomes")
    return Outputs(batch.n, 0.0, True, False, False, False).fill(batch).outcome()


def features_array(Assessor assessor):
    """Every robot's policy features (``features["obs"]``) as a new ``(N, 16)`` float32
    array."""
    cdef Outputs o = Outputs(assessor.n, 0.0, False, False, False, True)
    cdef Py_ssize_t i
    for i in range(assessor.n):
        ftc_write_outputs(&o.o, i, NULL, NULL, NULL, NULL, NULL, NULL, &assessor._ft[i])
    return o.features


def end_info(dict info, ended, ends, Batch batch, Assessor assessor, tuple metric_names,
             tuple count_metrics):
    """Add to the vector env's ``info`` the entries of the sub-envs whose episode ended
    (``ended``, ``(N,)`` bool; ``ends``, ``(N,)`` int64 end codes), each masked by
    ``ended``: with ``assessor``, ``localization`` (the episode metrics, :func:`summaries`,
    named ``metric_names``, int64 where ``count_metrics``), then ``is_success`` (the
    episode reached the goal: ``batch``'s outcomes) and ``episode_end``
    (:data:`END_NAMES`, "" elsewhere)."""
    cdef Py_ssize_t n = batch.n, i
    cdef int j
    if batch._oc == NULL:
        raise ValueError("batch must be bound to outcomes")
    cdef const uint8_t *e = <const uint8_t *>_plain_ptr(ended, "ended", np.bool_, (n,),
                                                        False)
    cdef const int64_t *en = <const int64_t *>_plain_ptr(ends, "ends", np.int64, (n,), False)
    if assessor is not None:
        full = summaries(assessor, ended)
        info["localization"] = {
            metric_names[j]: full[j].astype(np.int64) if count_metrics[j] else full[j]
            for j in range(len(metric_names))}
        info["_localization"] = ended.copy()
    cdef cnp.ndarray success = _new(1, n, 0, cnp.NPY_BOOL)
    cdef uint8_t *su = <uint8_t *>cnp.PyArray_DATA(success)
    cdef cnp.ndarray codes = _new(1, n, 0, cnp.NPY_INTP)
    cdef cnp.npy_intp *co = <cnp.npy_intp *>cnp.PyArray_DATA(codes)
    for i in range(n):
        su[i] = e[i] and batch._oc[i].goal_done > 0
        co[i] = en[i] if e[i] else 0
    info["is_success"] = success
    info["_is_success"] = ended.copy()
    info["episode_end"] = _END_NAME_ARRAY.take(codes)
    info["_episode_end"] = ended.copy()


def summaries(Assessor assessor, select):
    """The episode metrics (``ftc_score_summary``: ``metrics.METRIC_NAMES``' order, the
    counts as floats) of the robots where ``select`` (``(N,)`` bool), as a new ``(13, N)``
    float64 array, zeros in the other columns."""
    cdef Py_ssize_t n = assessor.n, i
    cdef int j
    cdef const uint8_t *sel = <const uint8_t *>_plain_ptr(select, "select", np.bool_, (n,),
                                                          False)
    cdef cnp.ndarray out = np.zeros((13, n))
    cdef double *o = <double *>cnp.PyArray_DATA(out)
    cdef double v[13]
    for i in range(n):
        if sel[i]:
            ftc_score_summary(&assessor._s[i], v)
            for j in range(13):
                o[j * n + i] = v[j]
    return out
