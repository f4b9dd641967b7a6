"""The Ray backend of the experiments (``--backend ray``) and the RLlib example.

The tests that need Ray are skipped when it is not installed (the ``ray`` extra:
``pip install 'ftc_gym[ray]'``; ``make`` installs it); the checks of the arguments and of
the message without Ray run everywhere.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ftc_gym.cli import main
from ftc_gym.estimation.modes import MODES
from ftc_gym.experiments.reproduce import reproduce
from ftc_gym.experiments.runner import BACKENDS, Trial, _pool_context, ray_session, run_trials

#: the Ray integration tests (~50 s of Ray start-ups and an RLlib run): `make test-ray`
pytestmark = pytest.mark.ray

ROOT = Path(__file__).resolve().parents[1]
HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason="Ray is not installed (the ray extra: pip install 'ftc_gym[ray]')"
)


def same_value(a: Any, b: Any) -> bool:
    """Exactly equal, NaN equal to NaN, arrays element by element."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_value(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(same_value(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def assert_same_files(a: Path, b: Path) -> None:
    for name in ("summary.json", "trials.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.fixture(scope="module")
def ray_2cpu():  # noqa: ANN201
    """A local 2-CPU Ray instance for the tests of this module that run in-process."""
    with ray_session(num_cpus=2) as ray:
        assert ray.cluster_resources()["CPU"] == 2
        yield ray


# -- without Ray, and bad arguments (no Ray needed) ---------------------------------------


def test_backend_ray_without_ray_says_how_to_install(tmp_path, monkeypatch, capsys) -> None:  # noqa: ANN001
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "res"
    with pytest.raises(ImportError, match=r"backend='ray'.*pip install 'ftc_gym\[ray\]'"):
        reproduce(out=out, quick=True, backend="ray", progress=False)
    assert not out.exists()  # refused before anything is written
    with pytest.raises(ImportError, match=r"pip install 'ftc_gym\[ray\]'"):
        run_trials([Trial("model", 0)], backend="ray")
    assert (
        main(["reproduce", "--quick", "--backend", "ray", "--out", str(out), "--no-progress"]) == 2
    )
    err = capsys.readouterr().err
    assert "--backend ray needs Ray" in err and "pip install 'ftc_gym[ray]'" in err, err
    assert not out.exists()
    assert _pool_context().get_start_method() == "fork"  # no Ray connection: fork


@pytest.mark.parametrize("backend", ["dask", "Ray", "", None, 1])
def test_bad_backend_is_refused(backend, tmp_path) -> None:  # noqa: ANN001
    assert BACKENDS == ("local", "ray")
    with pytest.raises(ValueError, match=r"backend must be one of 'local', 'ray'"):
        reproduce(out=tmp_path / "res", quick=True, backend=backend, progress=False)
    assert not (tmp_path / "res").exists()
    with pytest.raises(ValueError, match=r"backend must be one of 'local', 'ray'"):
        run_trials([Trial("model", 0)], backend=backend)


def test_bad_address_is_refused(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=r"address .*needs backend='ray'"):
        reproduce(out=tmp_path, quick=True, address="auto", progress=False)
    with pytest.raises(ValueError, match=r"address .*needs backend='ray'"):
        run_trials([Trial("model", 0)], address="auto")
    for bad in ("", "  ", 6379):
        with pytest.raises(ValueError, match=r"address must be a Ray cluster's address"):
            run_trials([Trial("model", 0)], backend="ray", address=bad)
    with pytest.raises(ValueError, match="workers"):
        reproduce(out=tmp_path, quick=True, workers=0, progress=False)


def test_unreachable_cluster_names_the_address(tmp_path, monkeypatch, capsys) -> None:  # noqa: ANN001
    """Ray's own connection error, reworded: the address, how to start a cluster."""
    import types

    def init(address=None, **_):  # noqa: ANN001, ANN202
        raise ConnectionError("Could not find any running Ray instance.")

    fake = types.SimpleNamespace(is_initialized=lambda: False, init=init)
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(ConnectionError, match=r"address='auto': cannot connect .*ray start --head"):
        run_trials([Trial("model", 0)], backend="ray", address="auto")
    out = tmp_path / "res"
    assert (
        main(
            [
                "reproduce",
                "--quick",
                "--backend",
                "ray",
                "--address",
                "auto",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "error: address='auto': cannot connect to a Ray cluster" in err, err
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--backend", "dask"], "--backend"),
        (["--address", "auto"], "--address ('auto') needs --backend ray"),
    ],
)
def test_cli_refuses_bad_backend_options(argv, needle, tmp_path, capsys) -> None:  # noqa: ANN001
    try:
        code = main(
            ["reproduce", "--quick", "--out", str(tmp_path / "res"), "--no-progress", *argv]
        )
    except SystemExit as exc:  # argparse's choices
        code = exc.code
    assert code == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "res").exists()


# -- with Ray ---------------------------------------------------------------------------


@needs_ray
def test_run_trials_on_ray_equal_local_for_any_workers(ray_2cpu) -> None:  # noqa: ANN001
    """Batches, a lone recorded trial (its per-step log through Ray's object store) and
    rows in trial order, for 1 and 3 batches per group."""
    trials = [
        Trial(mode, 20 + i, record=(mode == "model" and i == 0)) for mode in MODES for i in range(3)
    ]
    local = run_trials(trials, workers=1)
    assert "log" in local[0]
    seen: list[int] = []

    def progress(it, total):  # noqa: ANN001, ANN202
        assert total == len(trials)
        for row in it:
            seen.append(row["seed"])
            yield row

    for workers in (1, 3):
        seen.clear()
        rows = run_trials(trials, workers=workers, progress=progress, backend="ray")
        assert sorted(seen) == sorted(t.seed for t in trials)  # every row streamed once
        assert [(r["mode"], r["seed"]) for r in rows] == [(t.mode, t.seed) for t in trials]
        assert same_value(rows, local), workers
    assert ray_2cpu.is_initialized()  # a connection it did not open stays open


@needs_ray
def test_reproduce_on_ray_writes_the_local_files(ray_2cpu, tmp_path) -> None:  # noqa: ANN001
    """3 trials per mode, the tables and the one-option-at-a-time ablation. The local
    run's pool of 2 processes starts beside the open Ray connection (a fork server, not a
    fork: a forked child would share Ray's sockets and crash its raylet)."""
    a = reproduce(out=tmp_path / "local", trials=3, figures_on=False, progress=False, workers=2)
    b = reproduce(out=tmp_path / "ray", trials=3, figures_on=False, progress=False, backend="ray")
    assert_same_files(tmp_path / "local", tmp_path / "ray")
    assert same_value(a["extra"], b["extra"])  # the ablation too
    assert ray_2cpu.get(ray_2cpu.put(7)) == 7  # the instance is alive after both
    assert _pool_context().get_start_method() == "forkserver"


@needs_ray
def test_cli_reproduce_quick_starts_its_own_ray(tmp_path) -> None:  # noqa: ANN001
    """As a user runs it: a fresh process starts a local 2-CPU Ray instance, runs the
    quick reproduction with figures (recorded trials, cycles, the period sweep) and
    writes the same trials.csv and summary.json as --backend local."""
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "local"), "--no-progress"]) == 0
    cmd = [
        sys.executable,
        "-m",
        "ftc_gym.cli",
        "reproduce",
        "--quick",
        "--backend",
        "ray",
        "--workers",
        "2",
        "--out",
        str(tmp_path / "ray"),
        "--no-progress",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "wrote" in res.stdout
    assert_same_files(tmp_path / "local", tmp_path / "ray")


# -- the RLlib example ------------------------------------------------------------------


def _example() -> Any:
    spec = importlib.util.spec_from_file_location("rllib_ppo", ROOT / "examples" / "rllib_ppo.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_rllib_example_seeds_every_robot_of_every_runner_apart() -> None:
    """RLlib seeds env runner w with seed + w; sub-env i of that runner must start as the
    single env seeded (seed + w) * num_envs + i (no two robots share a seed)."""
    import gymnasium as gym

    ex = _example()
    kw = ex.training_env_kwargs()
    assert kw["random_start"] is True and kw["observation"] == "estimate"  # the zoo's task
    assert kw["reward"] == {
        "progress": 0.01,
        "cross_track": 0.0005,
        "time": 0.0,
        "goal": 1.0,
        "off_field": 0.1,
    }
    n = 3
    starts = []
    for w in (0, 1):
        venv = ex.make_env({**kw, "num_envs": n})
        assert type(venv.unwrapped).__name__ == "FTCMecanumVectorEnv"  # the native one
        obs, _ = venv.reset(seed=7 + w)
        venv.close()
        for i in range(n):
            env = ex.make_env(kw)
            single, _ = env.reset(seed=(7 + w) * n + i)
            env.close()
            np.testing.assert_array_equal(obs[i], single)
            starts.append(tuple(obs[i][:3]))
    assert len(set(starts)) == 2 * n  # random starts: every robot its own
    assert isinstance(ex.make_env(kw), gym.Env)


def test_rllib_policy_adapter_normalizes_and_clips_as_rllib() -> None:
    """The adapter's observation transform is RLlib's MeanStdFilter's (same state); its
    deterministic action is the Gaussian's mean clipped to [-1, 1]."""
    pytest.importorskip("ray", reason="the ray extra is not installed")
    import gymnasium as gym
    import torch
    from ray.rllib.utils.filter import MeanStdFilter, RunningStat

    ex = _example()
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 5.0, size=(50, 16))
    filt = MeanStdFilter((16,), demean=True, destd=True, clip=10.0)
    for x in data:
        filt(x)
    rs = RunningStat.from_state(filt.running_stats.to_state())

    class Module:  # an RLModule's inference interface, with a known output
        def forward_inference(self, batch):  # noqa: ANN001, ANN202
            obs = batch["obs"]
            mean = 3.0 * obs[:, :4]  # beyond [-1, 1] for some entries
            return {"action_dist_inputs": torch.cat([mean, torch.zeros_like(mean)], dim=1)}

        def get_inference_action_dist_cls(self):  # noqa: ANN202
            from ray.rllib.models.torch.torch_distributions import TorchDiagGaussian

            return TorchDiagGaussian

    pol = ex.RLlibPolicy(
        Module(), rs.mean, rs.std, 10.0, gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    )
    obs = rng.normal(3.0, 20.0, size=(8, 16)).astype(np.float32)
    expect = filt(obs.astype(np.float64), update=False).astype(np.float32)
    np.testing.assert_allclose(pol.normalize(obs), expect, rtol=1e-6, atol=1e-6)
    act, state = pol.predict(obs, state="s", episode_start=np.ones(8, bool))
    assert state == "s" and act.dtype == np.float32 and act.shape == (8, 4)
    np.testing.assert_allclose(act, np.clip(3.0 * pol.normalize(obs)[:, :4], -1, 1), rtol=1e-6)
    one, _ = pol.predict(obs[0])
    assert one.shape == (4,)
    sampled, _ = pol.predict(obs, deterministic=False)
    assert np.all(np.abs(sampled) <= 1.0) and not np.allclose(sampled, act)


@needs_ray
def test_rllib_example_smoke_run_trains_and_evaluates(tmp_path) -> None:  # noqa: ANN001
    """The example as a user runs it, tiny: 400 steps (2 iterations of 200) on one env
    runner of 2 robots, then the project's evaluation on 2 held-out seeds (~20 s here;
    the timeout keeps it bounded)."""
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "rllib_ppo.py"),
        "--timesteps",
        "400",
        "--num-env-runners",
        "1",
        "--num-envs",
        "2",
        "--train-batch-size",
        "200",
        "--minibatch-size",
        "100",
        "--num-epochs",
        "1",
        "--eval-episodes",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "training budget: " in res.stdout and "success rate: " in res.stdout, res.stdout
    training = json.loads((out / "training.json").read_text())
    assert training["timesteps"] >= 400 and training["iterations"] == 2
    assert training["num_env_runners"] == 1 and training["num_envs"] == 2
    ev = json.loads((out / "evaluation.json").read_text())["rllib-ppo"]
    assert ev["episodes"] == 2 and 0.0 <= ev["success_rate"] <= 1.0
    assert ev["env_kwargs"] == {"observation": "estimate"}  # no curriculum, no reward
    assert math.isfinite(ev["mean_cross_track"]) and math.isfinite(ev["rmse_xy"])
    assert (out / "checkpoint").is_dir() and (out / "evaluation.md").is_file()


def test_rllib_example_refuses_overlapping_seeds(capsys) -> None:  # noqa: ANN001
    ex = _example()
    with pytest.raises(SystemExit):
        ex.parse_args(["--seed", "12500", "--num-envs", "8"])  # 100000.. are evaluation's
    assert "overlap the evaluation seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ex.parse_args(["--minibatch-size", "8192"])
    assert "--minibatch-size" in capsys.readouterr().err
