"""``ftc-gym benchmark-rl``: acting on an estimate, measured.

PPO is trained in every observation regime (:mod:`ftc_gym.regimes`: the EKF estimate with
and without its variances, the oracle truth, the raw sensor packet, the packet with path
features) and sb3-contrib's RecurrentPPO on the raw packet (the memory baseline), each
with several training seeds and the same number of env steps. Every trained policy is
then evaluated on the same held-out seeds in every test condition (noise scales, camera
frame dropout, camera off), all episodes of a condition stepped together in the native
vector env (:func:`ftc_gym.experiments.runner.run_episodes`). Pure pursuit and the shipped
policies are evaluated alongside as references (nothing to train).

The results are summarised across training seeds: the mean success rate and mean
episode time, each with a 95 % confidence interval (Student's t over the seeds). Written
to ``out``: ``benchmark.json`` (the settings, every run's training cost and results, the
summary), ``benchmark.md`` (the tables) and ``benchmark.png`` (success and time against
noise scale). Each run's folder (``out/runs/<entry>/seed<k>``) keeps its policy and its
results; a run whose results are there for the same settings is reused, so an
interrupted benchmark picks up where it stopped.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ftc_gym.config import make_config
from ftc_gym.output import check_folder
from ftc_gym.regimes import OBSERVATIONS

__all__ = [
    "BenchmarkConfig",
    "Entry",
    "Condition",
    "benchmark_rl",
    "t_quantile_975",
    "summarize",
    "ENTRY_NAMES",
    "REFERENCES",
]


@dataclass(frozen=True)
class Entry:
    """A policy family to train: ``algo`` (:data:`ftc_gym.agents.rl.ALGOS`) on the
    regime ``observation``."""

    algo: str
    observation: str

    @property
    def name(self) -> str:
        """``<algo>/<observation>`` (``ppo/estimate``, ``ppo_lstm/raw``, ...)."""
        return f"{self.algo}/{self.observation}"


@dataclass(frozen=True)
class Condition:
    """A test condition: a name and the ``gymnasium.make`` keywords that set it up (on
    top of what each policy was trained on); ``noise_scale`` for the figure's x axis
    (None: not a noise-scale condition)."""

    name: str
    env_kwargs: dict[str, Any]
    noise_scale: float | None = None


#: The benchmark's policy families, in table order: PPO in each regime, then the memory
#: baseline.
ENTRY_NAMES = (*(f"ppo/{o}" for o in OBSERVATIONS), "ppo_lstm/raw")
#: The reference policies evaluated beside them (``ftc-gym evaluate --policy`` names).
REFERENCES = ("pure-pursuit", "shipped", "shipped-truth", "robust")


def _entry(name: str) -> Entry:
    algo, _, obs = name.partition("/")
    return Entry(algo, obs)


def _check_int(name: str, v: Any, low: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"BenchmarkConfig.{name} must be an int >= {low}, got {v!r}")


@dataclass(frozen=True)
class BenchmarkConfig:
    """What ``ftc-gym benchmark-rl`` trains and evaluates.

    - ``entries``: the policy families (:data:`ENTRY_NAMES`, ``<algo>/<regime>``).
    - ``seeds``: training seeds per family (run k trains with seed ``1000 k``: its envs
      are seeded ``1000 k .. 1000 k + n_envs - 1``).
    - ``timesteps``: env steps per training run (the same for every family; rounded up to
      whole rollouts).
    - ``episodes``: evaluation episodes per condition, seeds ``eval_seed ..`` (held out
      from training).
    - ``noise_scales``: the noise-scale conditions (every noise variance of the world
      times the scale; the policies' filters keep the paper's noise model).
    - ``dropout``: the camera frame dropout of the dropout condition (probability that a
      frame with an image in view is lost; None: no such condition); ``camera_off``: a
      condition with the camera disabled (odometry only).
    - ``references``: reference policies evaluated too (:data:`REFERENCES`).
    - ``workers``: training runs at a time (processes; one core each).
    - ``conf_dir``: a folder of zoo files (``<algo>.yml``) with the hyperparameters and
      training env settings (default the shipped ``agents/zoo``).
    """

    entries: tuple[str, ...] = ENTRY_NAMES
    seeds: int = 5
    timesteps: int = 1_000_000
    episodes: int = 100
    eval_seed: int = 100_000
    noise_scales: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
    dropout: float | None = 0.5
    camera_off: bool = True
    references: tuple[str, ...] = REFERENCES
    workers: int = 2
    conf_dir: str | None = None

    def __post_init__(self) -> None:
        from ftc_gym.agents.rl import ALGOS, load_hyperparams

        object.__setattr__(self, "entries", tuple(self.entries))
        object.__setattr__(self, "references", tuple(self.references))
        object.__setattr__(self, "noise_scales", tuple(float(x) for x in self.noise_scales))
        if not self.entries and not self.references:
            raise ValueError("BenchmarkConfig: nothing to evaluate (no entries, no references)")
        for e in self.entries:
            en = _entry(e) if isinstance(e, str) else None
            if en is None or en.algo not in ALGOS or en.observation not in OBSERVATIONS:
                raise ValueError(
                    f"BenchmarkConfig.entries: {e!r} is not <algo>/<regime> with "
                    f"algo in {ALGOS} and regime in {OBSERVATIONS}"
                )
        if len(set(self.entries)) != len(self.entries):
            raise ValueError(f"BenchmarkConfig.entries has duplicates: {self.entries}")
        for r in self.references:
            if r not in REFERENCES:
                raise ValueError(f"BenchmarkConfig.references: {r!r} is not one of {REFERENCES}")
        _check_int("seeds", self.seeds, 1)
        _check_int("timesteps", self.timesteps, 1)
        _check_int("episodes", self.episodes, 1)
        _check_int("eval_seed", self.eval_seed, 0)
        _check_int("workers", self.workers, 1)
        if self.eval_seed < 1000 * self.seeds + 1024:  # the training envs' seeds
            raise ValueError(
                f"BenchmarkConfig.eval_seed ({self.eval_seed}) overlaps the "
                "training seeds: use 1000 * seeds + 1024 or more"
            )
        for x in self.noise_scales:
            if not (math.isfinite(x) and 0.0 <= x <= 1000.0):
                raise ValueError(f"BenchmarkConfig.noise_scales: each in [0, 1000], got {x!r}")
        if self.dropout is not None and not (
            isinstance(self.dropout, (int, float)) and 0.0 < self.dropout < 1.0
        ):
            raise ValueError(
                f"BenchmarkConfig.dropout must be in (0, 1) or None, got {self.dropout!r}"
            )
        if not isinstance(self.camera_off, bool):
            raise ValueError(f"BenchmarkConfig.camera_off must be a bool, got {self.camera_off!r}")
        if self.conf_dir is not None:
            object.__setattr__(self, "conf_dir", str(self.conf_dir))
            for e in self.entries:  # each family's file is there and reads
                load_hyperparams(_entry(e).algo, self.conf_dir)
        if not self.conditions:
            raise ValueError(
                "BenchmarkConfig: no test condition (noise_scales empty, no "
                "dropout, camera_off False)"
            )

    @classmethod
    def quick(cls, **overrides: Any) -> BenchmarkConfig:
        """A look in a minute or two (CI): every family, 2 seeds of 8 192 steps, 10
        episodes at noise 1 and 16 and with dropout; pure pursuit as the reference."""
        kw: dict[str, Any] = {
            "seeds": 2,
            "timesteps": 8192,
            "episodes": 10,
            "noise_scales": (1.0, 16.0),
            "camera_off": False,
            "references": ("pure-pursuit",),
        }
        return cls(**{**kw, **overrides})

    @property
    def conditions(self) -> tuple[Condition, ...]:
        """The test conditions, in table order."""
        out = [Condition(f"noise {x:g}", {"noise_scale": x}, x) for x in self.noise_scales]
        if self.dropout is not None:
            out.append(
                Condition(
                    f"dropout {100 * self.dropout:g} %",
                    {"camera": {"dropout": float(self.dropout)}},
                )
            )
        if self.camera_off:
            out.append(Condition("camera off", {"camera": {"enabled": False}}))
        return tuple(out)


# -- statistics ----------------------------------------------------------------------------
#: Student's t 0.975 quantiles for 1..30 degrees of freedom (two-sided 95 %).
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t_quantile_975(dof: int) -> float:
    """Student's t 0.975 quantile with ``dof`` degrees of freedom (>= 1): the table to
    30, then the normal's 1.960 plus the first two terms of its series in 1/dof (the
    Cornish-Fisher expansion; error below 0.0005)."""
    if isinstance(dof, bool) or not isinstance(dof, int) or dof < 1:
        raise ValueError(f"dof must be an int >= 1, got {dof!r}")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * dof) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * dof**2)


def summarize(values: Sequence[float]) -> dict[str, Any]:
    """Mean and 95 % confidence half-width (``ci95``; Student's t over the values, None
    for one value) of per-seed results, and the values themselves."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError("summarize needs at least one value")
    ci = None
    if v.size > 1:
        ci = float(t_quantile_975(int(v.size) - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return {"mean": float(v.mean()), "ci95": ci, "values": v.tolist()}


# -- one run -------------------------------------------------------------------------------
def _evaluate_policy(
    policy: Any,
    make_kwargs: dict[str, Any],
    conditions: Sequence[Condition],
    episodes: int,
    eval_seed: int,
) -> dict[str, dict[str, Any]]:
    """``{condition: evaluation entry}`` of one policy: ``episodes`` episodes per
    condition stepped together in the native vector env."""
    from ftc_gym.agents.pure_pursuit import PurePursuit
    from ftc_gym.agents.rl import merge_settings
    from ftc_gym.experiments.evaluation import summarize_episodes
    from ftc_gym.experiments.runner import run_episodes
    from ftc_gym.vector import FTCMecanumVectorEnv

    out: dict[str, dict[str, Any]] = {}
    seeds = list(range(eval_seed, eval_seed + episodes))
    for c in conditions:
        kw = merge_settings(make_kwargs, c.env_kwargs)
        venv = FTCMecanumVectorEnv(episodes, **kw)
        pol = policy
        if isinstance(policy, PurePursuit):  # the env's path and geometry, a robot per seed
            pol = PurePursuit.for_env(venv, policy.config, n_envs=episodes)
        t0 = time.perf_counter()
        rows = run_episodes(venv, pol, seeds)
        venv.close()
        entry = summarize_episodes(rows, kw)
        entry["wall_time_s"] = time.perf_counter() - t0
        out[c.name] = entry
    return out


def _run_key(cfg: BenchmarkConfig, entry: str, seed: int) -> dict[str, Any]:
    """What a run's results depend on (a run folder with the same key is reused)."""
    from ftc_gym.agents.rl import load_hyperparams, settings_as_data

    hp = settings_as_data(load_hyperparams(_entry(entry).algo, cfg.conf_dir), "hyperparams")
    return {
        "entry": entry,
        "seed": seed,
        "timesteps": cfg.timesteps,
        "hyperparams": hp,
        "episodes": cfg.episodes,
        "eval_seed": cfg.eval_seed,
        "conditions": [asdict(c) for c in cfg.conditions],
    }


def _train_and_evaluate(cfg: BenchmarkConfig, entry: str, seed: int, folder: str) -> dict[str, Any]:
    """Train one run, save it in ``folder``, evaluate it in every condition."""
    import shutil

    from ftc_gym.agents.rl import LearnedPolicy, train

    e = _entry(entry)
    conf = None if cfg.conf_dir is None else FsPath(cfg.conf_dir) / f"{e.algo}.yml"
    # the folder is this benchmark's own: a run there without a matching result.json is
    # stale (other settings) or was cut short, and is trained again from scratch
    shutil.rmtree(folder, ignore_errors=True)
    res = train(
        e.algo,
        cfg.timesteps,
        seed,
        folder,
        observation=e.observation,
        checkpoint_freq=0,
        progress_bar=False,
        conf_file=conf,
        verbose=False,
    )
    pol = LearnedPolicy.load(folder)  # the saved, pickle-free policy is what is evaluated
    ev = _evaluate_policy(pol, pol.make_kwargs, cfg.conditions, cfg.episodes, cfg.eval_seed)
    return {
        **_run_key(cfg, entry, seed),
        "train": {
            "wall_time_s": res.wall_time_s,
            "fps": res.fps,
            "timesteps": res.timesteps,
            "final_success_rate": res.success_rate,
        },
        "eval": ev,
    }


def _evaluate_reference(cfg: BenchmarkConfig, name: str) -> dict[str, Any]:
    from ftc_gym.experiments.evaluation import load_policy

    pol, kw = load_policy(name)
    return {
        "reference": name,
        "eval": _evaluate_policy(pol, kw, cfg.conditions, cfg.episodes, cfg.eval_seed),
    }


def _run_job(job: tuple[int, tuple[Any, ...]]) -> tuple[int, dict[str, Any]]:
    """A pool worker's job: ``(k, args)`` -> ``(k, _train_and_evaluate(*args))``."""
    k, args = job
    return k, _train_and_evaluate(*args)


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


# -- the benchmark -------------------------------------------------------------------------
@dataclass
class _Job:
    entry: str
    seed: int
    folder: FsPath
    result: dict[str, Any] | None = field(default=None)


def _load_done(job: _Job, key: dict[str, Any]) -> dict[str, Any] | None:
    p = job.folder / "result.json"
    if not p.is_file():
        return None
    try:
        res = json.loads(p.read_text())
    except json.JSONDecodeError:
        return None
    same = {k: res.get(k) for k in key} == json.loads(json.dumps(key))
    return res if same else None


def benchmark_rl(
    config: BenchmarkConfig | None = None,
    out: str | FsPath = "results/benchmark_rl",
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the benchmark (see the module docstring); returns ``benchmark.json``'s mapping."""
    cfg = BenchmarkConfig() if config is None else config
    say = log or (lambda s: None)
    for c in cfg.conditions:  # a bad condition is refused before an hour of training
        try:
            make_config(None, **c.env_kwargs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"condition {c.name!r}: {exc}") from exc
    outdir = check_folder(out, "out")
    outdir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    jobs = [
        _Job(e, 1000 * k, outdir / "runs" / e.replace("/", "_") / f"seed{1000 * k}")
        for e in cfg.entries
        for k in range(cfg.seeds)
    ]
    todo = []
    for j in jobs:
        j.result = _load_done(j, _run_key(cfg, j.entry, j.seed))
        if j.result is None:
            todo.append(j)
    if len(todo) < len(jobs):
        say(f"reusing {len(jobs) - len(todo)} finished run(s) in {outdir / 'runs'}")
    _run_jobs(cfg, todo, progress, say)
    refs = []
    for name in cfg.references:
        try:
            refs.append(_evaluate_reference(cfg, name))
        except (FileNotFoundError, ValueError) as exc:  # e.g. no robust policy shipped
            say(f"reference {name!r} skipped: {exc}")
    results = [j.result for j in jobs]
    doc = {
        "config": {**asdict(cfg), "conditions": [asdict(c) for c in cfg.conditions]},
        "runs": results,
        "references": refs,
        "summary": _summary(cfg, results, refs),
        "cost": {
            "wall_time_s": time.perf_counter() - t_start,
            "training_s": float(sum(r["train"]["wall_time_s"] for r in results)),
            "reused_runs": len(jobs) - len(todo),
            "workers": cfg.workers,
            "cpus": os.cpu_count(),
        },
    }
    (outdir / "benchmark.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    (outdir / "benchmark.md").write_text(tables(doc))
    plot_benchmark(outdir / "benchmark.png", doc)
    return doc


def _run_jobs(
    cfg: BenchmarkConfig, todo: list[_Job], progress: bool, say: Callable[[str], None]
) -> None:
    """Train and evaluate the runs of ``todo``, each result saved as it comes."""
    bar = None
    if progress and todo:
        from ftc_gym.progress import progress_bar

        bar = progress_bar(total=len(todo), desc="train + evaluate", unit="run")

    def finish(j: _Job, res: dict[str, Any]) -> None:
        j.folder.mkdir(parents=True, exist_ok=True)
        (j.folder / "result.json").write_text(json.dumps(res, indent=2, allow_nan=False))
        j.result = res
        if bar is not None:
            bar.update(1)
        else:
            s = _headline(res)
            say(
                f"{j.entry} seed {j.seed}: {res['train']['timesteps']:,d} steps in "
                f"{res['train']['wall_time_s']:.0f} s; {s}"
            )

    if cfg.workers == 1 or len(todo) <= 1:
        _worker_init()
        for j in todo:
            finish(j, _train_and_evaluate(cfg, j.entry, j.seed, str(j.folder)))
    elif todo:
        # spawn: a fresh interpreter per worker (no inherited torch threads or locks).
        # Leaving the block terminates the workers: on Ctrl-C or a failed run nothing goes
        # on training in the background (the finished runs' results are already saved).
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(cfg.workers, len(todo)), initializer=_worker_init) as pool:
            args = [(cfg, j.entry, j.seed, str(j.folder)) for j in todo]
            for k, res in pool.imap_unordered(_run_job, enumerate(args)):
                finish(todo[k], res)
    if bar is not None:
        bar.close()


def _headline(res: dict[str, Any]) -> str:
    return ", ".join(f"{c} {100 * v['success_rate']:.0f} %" for c, v in res["eval"].items())


def _summary(
    cfg: BenchmarkConfig, runs: list[dict[str, Any]], refs: list[dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """``{policy: {condition: {"success": summarize(..), "time": summarize(..)}}}``."""
    out: dict[str, dict[str, Any]] = {}
    for e in cfg.entries:
        mine = [r for r in runs if r["entry"] == e]
        out[e] = {
            c.name: {
                "success": summarize([r["eval"][c.name]["success_rate"] for r in mine]),
                "time": summarize([r["eval"][c.name]["mean_time_s"] for r in mine]),
            }
            for c in cfg.conditions
        }
    for r in refs:
        out[r["reference"]] = {
            c: {"success": summarize([v["success_rate"]]), "time": summarize([v["mean_time_s"]])}
            for c, v in r["eval"].items()
        }
    return out


def _cell(s: dict[str, Any], scale: float, digits: int) -> str:
    m = f"{scale * s['mean']:.{digits}f}"
    return m if s["ci95"] is None else f"{m} ± {scale * s['ci95']:.{digits}f}"


def tables(doc: dict[str, Any]) -> str:
    """The markdown tables of a benchmark (success rate, then mean episode time)."""
    c = doc["config"]
    conds = [x["name"] for x in c["conditions"]]
    head = "| policy | " + " | ".join(conds) + " |"
    rule = "| --- " * (len(conds) + 1) + "|"
    cost = doc["cost"]
    lines = [
        f"{c['seeds']} training seeds x {c['timesteps']:,d} env steps per family; "
        f"{c['episodes']} evaluation episodes per condition (seeds {c['eval_seed']}..); "
        "mean ± 95 % confidence half-width across training seeds (references: one "
        f"policy, no interval). Ran in {cost['wall_time_s'] / 60:.1f} min "
        f"({cost['training_s'] / 60:.1f} min of training over {cost['workers']} "
        f"worker(s); {cost['reused_runs']} run(s) reused).",
        "",
        "Success rate (%)",
        "",
        head,
        rule,
    ]
    summ = doc["summary"]
    for name, row in summ.items():
        lines.append(
            f"| {name} | " + " | ".join(_cell(row[k]["success"], 100, 0) for k in conds) + " |"
        )
    lines += ["", "Mean episode time (s; a failure counts its full time limit)", "", head, rule]
    for name, row in summ.items():
        lines.append(f"| {name} | " + " | ".join(_cell(row[k]["time"], 1, 2) for k in conds) + " |")
    return "\n".join(lines) + "\n"


def plot_benchmark(path: FsPath, doc: dict[str, Any]) -> Any:
    """Success rate and mean time against noise scale, a line per policy (the mean over
    training seeds, each seed a faint dot, the 95 % interval a band clipped to the
    possible range); the other conditions as points at the right."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    conds = doc["config"]["conditions"]
    noise = [c for c in conds if c["noise_scale"] is not None]
    other = [c for c in conds if c["noise_scale"] is None]
    summ = doc["summary"]
    fig = Figure(figsize=(13, 5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    xs = np.array([c["noise_scale"] for c in noise], dtype=float)
    right = xs[xs > 0].max() if (xs > 0).any() else 1.0
    spots = [right * 2.0 ** (1.5 + 1.2 * j) for j in range(len(other))]
    top = max((v["time"]["mean"] for row in summ.values() for v in row.values()), default=1.0)
    panels = (
        (axes[0], "success", 100.0, (0.0, 100.0)),
        (axes[1], "time", 1.0, (0.0, top)),
    )
    for k, (name, row) in enumerate(summ.items()):
        jitter = 2.0 ** (0.5 * (k / max(len(summ) - 1, 1) - 0.5))  # side by side
        for ax, what, scale, limits in panels:
            where = _Where(noise, other, xs, spots, jitter)
            _plot_policy(ax, name, row, what, scale, limits, f"C{k % 10}", where)
    for ax, label in ((axes[0], "success rate (%)"), (axes[1], "mean episode time (s)")):
        ax.set_xscale("log", base=2)
        ax.set_xticks(
            [*xs[xs > 0], *spots],
            [f"{x:g}" for x in xs[xs > 0]] + [c["name"] for c in other],
            rotation=30,
        )
        ax.set_xlabel("noise scale (every noise variance times this) | other conditions")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-3, 103)
    axes[1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    c = doc["config"]
    fig.suptitle(
        f"FTCMecanum-v0 RL benchmark: {c['seeds']} seeds x {c['timesteps']:,d} steps "
        f"per family, {c['episodes']} held-out episodes per point\n(lines: mean "
        "over seeds; dots: each seed; bands: 95 % intervals; dashed: reference "
        "policies)"
    )
    fig.savefig(path, dpi=110)
    return fig


@dataclass(frozen=True)
class _Where:
    """Where a policy's points go on :func:`plot_benchmark`'s axes."""

    noise: list[dict[str, Any]]  # the noise-scale conditions
    other: list[dict[str, Any]]  # the others, at ``spots`` right of them
    xs: np.ndarray  # the noise scales
    spots: list[float]
    jitter: float  # this policy's factor on x, so that policies stand side by side


def _plot_policy(
    ax: Any,
    name: str,
    row: dict[str, Any],
    what: str,
    scale: float,
    limits: tuple[float, float],
    colour: str,
    at: _Where,
) -> None:
    """One policy's ``what`` (success or time) on ``ax``: the line over noise scales, its
    band and per-seed dots, and a point with an error bar per other condition."""
    lo, hi = limits
    ref = name in REFERENCES
    xs_plot = np.where(at.xs > 0, at.xs, np.nan)  # a log axis: noise 0 has no place on it
    m = np.array([row[c["name"]][what]["mean"] for c in at.noise]) * scale
    ax.plot(xs_plot, m, label=name, ls="--" if ref else "-", marker="o", ms=3, color=colour)
    ci = [row[c["name"]][what]["ci95"] for c in at.noise]
    if all(v is not None for v in ci):
        h = np.array(ci) * scale
        ax.fill_between(
            xs_plot, np.clip(m - h, lo, hi), np.clip(m + h, lo, hi), color=colour, alpha=0.08, lw=0
        )
        for j, c in enumerate(at.noise):
            vals = np.array(row[c["name"]][what]["values"]) * scale
            x = np.full(vals.size, xs_plot[j] * at.jitter)
            ax.plot(x, vals, ".", ms=3, color=colour, alpha=0.35)
    for j, c in enumerate(at.other):
        s = row[c["name"]][what]
        err = None
        if s["ci95"] is not None:
            mm, hh = s["mean"] * scale, s["ci95"] * scale
            err = [[mm - max(mm - hh, lo)], [min(mm + hh, hi) - mm]]
        x = at.spots[j] * at.jitter
        ax.errorbar([x], [s["mean"] * scale], yerr=err, fmt="s", ms=4, color=colour, elinewidth=0.8)
