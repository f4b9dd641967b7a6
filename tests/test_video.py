"""Video: ``examples/record_video.py`` (``gymnasium.wrappers.RecordVideo``) writes an mp4."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import gymnasium
import numpy as np
import pytest

import ftc_gym  # noqa: F401  (registers FTCMecanum-v0)

pytest.importorskip("moviepy", reason="RecordVideo writes mp4 files with moviepy (the video extra)")
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="moviepy's ffmpeg")

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "record_video.py"


def _example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("record_video", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_example_writes_a_playable_mp4_of_the_episode(tmp_path: Path, capsys) -> None:
    """A 0.3 s episode (30 control steps): the mp4 holds the reset frame and one frame per
    step, 600 x 600 at the env's 100 frames per second."""
    out = tmp_path / "videos"
    _example().main(["--out", str(out), "--episode-time", "0.3", "--every", "4"])
    (mp4,) = out.glob("*.mp4")
    assert mp4.name == "pure-pursuit-episode-0.mp4"
    assert mp4.stat().st_size > 1000
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert frames == 31
    assert seconds == pytest.approx(0.31, abs=0.011)
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    assert tuple(meta["size"]) == (600, 600) and meta["fps"] == pytest.approx(100.0)
    first = np.frombuffer(next(reader), dtype=np.uint8)
    assert first.size == 600 * 600 * 3 and first.std() > 10.0  # a picture, not a blank
    reader.close()
    printed = capsys.readouterr().out
    assert "time_limit after 0.30 s" in printed and str(mp4) in printed


def test_render_every_draws_every_kth_frame_and_repeats_it_in_between() -> None:
    module = _example()
    env = gymnasium.make("FTCMecanum-v0", render_mode="rgb_array", observation="raw")
    wrapped = module.RenderEvery(env, 3)
    wrapped.reset(seed=0)
    frames = [wrapped.render()]
    for _ in range(6):
        wrapped.step(np.full(4, 0.8, dtype=np.float32))
        frames.append(wrapped.render())
    # calls 0, 3, 6 draw; the others return the very same array as the call before
    new = [i == 0 or frames[i] is not frames[i - 1] for i in range(len(frames))]
    assert new == [True, False, False, True, False, False, True]
    assert not np.array_equal(frames[0], frames[3])  # the robot moved in between
    wrapped.reset(seed=0)
    assert wrapped.render() is not frames[-1]  # a reset draws a fresh frame
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="every"):
            module.RenderEvery(env, bad)
    wrapped.close()
