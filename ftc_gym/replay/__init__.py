"""Log replay and export: run any estimator over recorded sensor data.

- :func:`load_log` reads a log (the format's CSV / Parquet file with its sidecar, or a
  Road Runner FlightRecorder ``.log``) into a :class:`Log`; :func:`read_log` /
  :func:`write_log` the format alone (:mod:`ftc_gym.replay.format`).
- :func:`replay` runs an estimator over it (:class:`ReplayResult`: the estimates, their
  covariances, ``info["localization"]``'s metrics with truth, the gaps).
- :class:`RecordLog` records simulated episodes in the format, truth included.
- :mod:`ftc_gym.replay.wpilog` exports to a WPILib data log for AdvantageScope.

``docs/replay.md`` has the format, the Road Runner mapping and the CLI.
"""

from ftc_gym.replay.format import Log, LogError, LogMeta, read_log, write_log
from ftc_gym.replay.record import RecordLog
from ftc_gym.replay.run import ReplayResult, replay
from ftc_gym.replay.sources import load_log, road_runner_log

__all__ = [
    "Log",
    "LogError",
    "LogMeta",
    "RecordLog",
    "ReplayResult",
    "load_log",
    "read_log",
    "replay",
    "road_runner_log",
    "write_log",
]
