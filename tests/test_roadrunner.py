"""Road Runner FlightRecorder logs: the byte reader and the quickstart channels as columns.

The logs are built byte by byte by the small writer below, written from the format
(road-runner-ftc ``LogFile.kt``, section 4 of the shared spec ``todays-robots.md``), not with
the module's decoder.
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest

from ftc_gym.config import RobotGeometry
from ftc_gym.kinematics import wheel_matrix
from ftc_gym.replay.roadrunner import (
    RoadRunnerLog,
    read_road_runner,
    road_runner_data,
)

# ----------------------------------------------------------------------------- a writer

INT, LONG, DOUBLE, STRING, BOOLEAN = "int", "long", "double", "string", "boolean"
_TAG = {INT: 1, LONG: 2, DOUBLE: 3, STRING: 4, BOOLEAN: 5}
_PACK = {INT: ">i", LONG: ">q", DOUBLE: ">d"}
DIRECTIONS = ("UP", "DOWN", "FORWARD", "BACKWARD", "LEFT", "RIGHT")


def struct_(**fields):
    """A struct schema with its fields sorted by name, as Road Runner's TreeMap writes them."""
    return {name: fields[name] for name in sorted(fields)}


def enum(*names):
    return ("enum", names)


def array(element):
    return ("array", element)


def string_bytes(text: str) -> bytes:
    b = text.encode("utf-8")
    return struct.pack(">i", len(b)) + b


def schema_bytes(schema) -> bytes:
    if isinstance(schema, str):
        return struct.pack(">i", _TAG[schema])
    if isinstance(schema, dict):
        out = struct.pack(">ii", 0, len(schema))
        for name, sub in schema.items():
            out += string_bytes(name) + schema_bytes(sub)
        return out
    if schema[0] == "enum":
        return struct.pack(">ii", 6, len(schema[1])) + b"".join(map(string_bytes, schema[1]))
    return struct.pack(">i", 7) + schema_bytes(schema[1])


def arrays_in(schema) -> int:
    if isinstance(schema, dict):
        return sum(arrays_in(s) for s in schema.values())
    if isinstance(schema, tuple) and schema[0] == "array":
        return 1 + arrays_in(schema[1])
    return 0


def value_bytes(schema, value) -> bytes:
    if isinstance(schema, dict):
        return b"".join(value_bytes(sub, value[name]) for name, sub in schema.items())
    if isinstance(schema, str):
        if schema == STRING:
            return string_bytes(value)
        if schema == BOOLEAN:
            return b"\x01" if value else b"\x00"
        return struct.pack(_PACK[schema], value)
    if schema[0] == "enum":
        return struct.pack(">i", schema[1].index(value))
    return struct.pack(">i", len(value)) + b"".join(value_bytes(schema[1], v) for v in value)


class Writer:
    """A Road Runner log: "RR", the version, then schema entries (v0: with the issue #22
    padding, 4 zero bytes per array schema at the end of the entry) and message entries."""

    def __init__(self, version: int = 1) -> None:
        self.version = version
        self.data = bytearray(b"RR" + struct.pack(">h", version))
        self.index: dict[str, int] = {}
        self.schema: dict[str, object] = {}

    def declare(self, channel: str, schema) -> None:
        self.index[channel] = len(self.index)
        self.schema[channel] = schema
        pad = b"\x00" * (4 * arrays_in(schema)) if self.version == 0 else b""
        self.data += struct.pack(">i", 0) + string_bytes(channel) + schema_bytes(schema) + pad

    def write(self, channel: str, schema, value) -> None:
        if channel not in self.index:
            self.declare(channel, schema)
        body = value_bytes(self.schema[channel], value)
        self.data += struct.pack(">ii", 1, self.index[channel]) + body

    def bytes(self) -> bytes:
        return bytes(self.data)


# ------------------------------------------------------------------- the quickstart classes

PVP = struct_(position=INT, velocity=INT, rawPosition=INT, rawVelocity=INT)
WHEEL_PARAMS = struct_(par0YTicks=DOUBLE, par1YTicks=DOUBLE, perpXTicks=DOUBLE)
INPUTS = struct_(par0=PVP, par1=PVP, perp=PVP, timestamp=LONG)
POSE = struct_(timestamp=LONG, x=DOUBLE, y=DOUBLE, heading=DOUBLE)
COMMAND = struct_(
    timestamp=LONG,
    voltage=DOUBLE,
    leftFrontPower=DOUBLE,
    leftBackPower=DOUBLE,
    rightBackPower=DOUBLE,
    rightFrontPower=DOUBLE,
)
DRIVE_COMMAND = struct_(
    timestamp=LONG,
    **{
        f"{axis}{kind}": DOUBLE
        for axis in ("forward", "lateral", "angular")
        for kind in ("Velocity", "Acceleration")
    },
)
_MECANUM_DOUBLES = (
    "inPerTick lateralInPerTick trackWidthTicks kS kV kA maxWheelVel minProfileAccel "
    "maxProfileAccel maxAngVel maxAngAccel axialGain lateralGain headingGain axialVelGain "
    "lateralVelGain headingVelGain"
).split()
MECANUM = struct_(
    logoFacingDirection=enum(*DIRECTIONS),
    usbFacingDirection=enum(*DIRECTIONS),
    **dict.fromkeys(_MECANUM_DOUBLES, DOUBLE),
)
#: a struct with an array that is not its last field: the v0 padding goes after the schema
SAMPLES = struct_(a_values=array(DOUBLE), flags=array(BOOLEAN), label=STRING, count=INT)


RR_WHEEL = {"par0YTicks": 1.0, "par1YTicks": -1.0, "perpXTicks": 0.0}


def mecanum_params(**changes) -> dict:
    p = {
        "logoFacingDirection": "FORWARD",
        "usbFacingDirection": "RIGHT",
        "inPerTick": 1.0,
        "lateralInPerTick": 1.0,
        "trackWidthTicks": 0.0,
        "kS": 0.0,
        "kV": 0.0,
        "kA": 0.0,
        "maxWheelVel": 50.0,
        "minProfileAccel": -30.0,
        "maxProfileAccel": 50.0,
        "maxAngVel": math.pi,
        "maxAngAccel": math.pi,
    }
    p.update(dict.fromkeys([n for n in _MECANUM_DOUBLES if n not in p], 0.0))
    p.update(changes)
    return p


def pvp(position: int, velocity: int = 0) -> dict:
    return {"position": position, "velocity": velocity, "rawPosition": -position, "rawVelocity": 7}


def inputs(timestamp: int, par0: int, par1: int, perp: int) -> dict:
    return {"timestamp": timestamp, "par0": pvp(par0), "par1": pvp(par1), "perp": pvp(perp)}


def quickstart_log(
    version: int = 1,
    *,
    params: dict | None = None,
    wheel=(-2000.0, 1500.0, 1200.0),
    samples: list[tuple[int, int, int, int]] = (),
    commands: list[dict] = (),
    poses: list[dict] = (),
    extra: bool = True,
) -> bytes:
    """A log as the quickstart writes it: pre-init, params, then INPUTS with commands and poses
    interleaved by timestamp."""
    w = Writer(version)
    w.write("OPMODE_PRE_INIT", LONG, 5)
    w.write("MECANUM_PARAMS", MECANUM, params or mecanum_params(inPerTick=0.002))
    y0, y1, x = wheel
    w.write(
        "THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, dict(par0YTicks=y0, par1YTicks=y1, perpXTicks=x)
    )
    events = [(s[0], 0, "THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(*s)) for s in samples]
    events += [(c["timestamp"], 1, "MECANUM_COMMAND", COMMAND, c) for c in commands]
    events += [(p["timestamp"], 2, "ESTIMATED_POSE", POSE, p) for p in poses]
    for _, _, channel, schema, value in sorted(events, key=lambda e: e[:2]):
        w.write(channel, schema, value)
    if extra:
        w.write(
            "SAMPLES", SAMPLES, {"a_values": [1.5, -2.0], "flags": [True], "label": "é", "count": 3}
        )
    return w.bytes()


SAMPLES_BASIC = [(1_000, 0, 0, 0), (11_000_000, 10, -20, 5), (31_000_000, 40, -20, -15)]


# ------------------------------------------------------------------------------ the reader


def every_kind_log(version: int) -> bytes:
    w = Writer(version)
    w.write("OPMODE_PRE_INIT", LONG, -(2**62))
    w.write("NAME", STRING, "dead wheels: ✓")
    w.write("FLAG", BOOLEAN, True)
    w.write("FLAG", BOOLEAN, False)
    w.write("COUNT", INT, -7)
    w.write("DOUBLES", array(DOUBLE), [0.25, -1e300, 3.0])
    w.write("DOUBLES", array(DOUBLE), [])
    w.write("NESTED", array(array(INT)), [[1, 2], [], [-3]])
    w.write("POSES", array(POSE), [{"timestamp": 1, "x": 1.0, "y": 2.0, "heading": 3.0}])
    w.write("NAMES", array(STRING), ["a", "", "bc"])
    w.write(
        "SAMPLES", SAMPLES, {"a_values": [9.0], "flags": [False, True], "label": "x", "count": 2}
    )
    w.write("MECANUM_PARAMS", MECANUM, mecanum_params(usbFacingDirection="UP"))
    w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(99, 1, -2, 3))
    return w.bytes()


EVERY_KIND = {
    "OPMODE_PRE_INIT": [-(2**62)],
    "NAME": ["dead wheels: ✓"],
    "FLAG": [True, False],
    "COUNT": [-7],
    "DOUBLES": [[0.25, -1e300, 3.0], []],
    "NESTED": [[[1, 2], [], [-3]]],
    "POSES": [[{"heading": 3.0, "timestamp": 1, "x": 1.0, "y": 2.0}]],
    "NAMES": [["a", "", "bc"]],
    "SAMPLES": [{"a_values": [9.0], "count": 2, "flags": [False, True], "label": "x"}],
    "MECANUM_PARAMS": [mecanum_params(usbFacingDirection="UP")],
    "THREE_DEAD_WHEEL_INPUTS": [inputs(99, 1, -2, 3)],
}


def test_version_0_and_1_decode_the_same_messages():
    v0, v1 = every_kind_log(0), every_kind_log(1)
    # array schemas: DOUBLES 1, NESTED 2, POSES 1, NAMES 1, SAMPLES 2 -> 7 paddings of 4 bytes
    assert len(v0) - len(v1) == 4 * 7
    (log0,), (log1,) = read_road_runner(v0), read_road_runner(v1)
    assert (log0.version, log1.version) == (0, 1)
    assert log0.messages == log1.messages == EVERY_KIND
    assert list(log0.messages) == list(EVERY_KIND)  # channel order = order of appearance
    assert log0.schemas == log1.schemas
    inputs_message = log1.messages["THREE_DEAD_WHEEL_INPUTS"][0]
    assert list(inputs_message) == ["par0", "par1", "perp", "timestamp"]
    assert list(inputs_message["par0"]) == ["position", "rawPosition", "rawVelocity", "velocity"]
    assert type(log1.messages["FLAG"][0]) is bool
    assert type(log1.messages["OPMODE_PRE_INIT"][0]) is int


def test_schemas_are_decoded_as_documented():
    (log,) = read_road_runner(every_kind_log(0))
    assert log.schemas["SAMPLES"] == {
        "a_values": ("array", "double"),
        "count": "int",
        "flags": ("array", "boolean"),
        "label": "string",
    }
    assert log.schemas["NESTED"] == ("array", ("array", "int"))
    assert log.schemas["MECANUM_PARAMS"]["logoFacingDirection"] == ("enum", DIRECTIONS)
    assert list(log.schemas["THREE_DEAD_WHEEL_INPUTS"]["perp"]) == [
        "position",
        "rawPosition",
        "rawVelocity",
        "velocity",
    ]


def test_version_0_padding_is_after_the_whole_schema_entry():
    # A struct whose array field is followed by others: a reader skipping the 4 bytes right after
    # the array schema would take them for the next field's name length.
    w = Writer(0)
    w.write("SAMPLES", SAMPLES, {"a_values": [1.0], "flags": [], "label": "ok", "count": 4})
    data = w.bytes()
    assert data.count(b"\x00" * 8 + struct.pack(">ii", 1, 0)) == 1  # the padding, then a message
    (log,) = read_road_runner(data)
    assert log.messages["SAMPLES"] == [{"a_values": [1.0], "count": 4, "flags": [], "label": "ok"}]
    # the same bytes read as version 1 are not a valid log: the padding is taken for an entry
    with pytest.raises(ValueError):
        read_road_runner(data[:2] + struct.pack(">h", 1) + data[4:])


def test_two_concatenated_logs_give_two_logs_with_their_own_channels(tmp_path):
    first = Writer(0)
    first.write("A", DOUBLE, 1.0)
    first.write("B", array(INT), [1])
    second = Writer(1)
    second.write("C", STRING, "c")  # index 0 again: channels reset with the header
    second.write("A", INT, 5)  # a channel may have another class in another log
    second.write("C", STRING, "d")
    data = first.bytes() + second.bytes()
    path = tmp_path / "two.log"
    path.write_bytes(data)
    for source in (data, path, str(path)):
        logs = read_road_runner(source)
        assert [log.version for log in logs] == [0, 1]
        assert logs[0].messages == {"A": [1.0], "B": [[1]]}
        assert logs[1].messages == {"C": ["c", "d"], "A": [5]}
        assert logs[1].schemas == {"C": "string", "A": "int"}
        assert all(isinstance(log, RoadRunnerLog) for log in logs)


def test_a_header_alone_is_an_empty_log_and_declared_channels_start_empty():
    w = Writer(1)
    w.declare("OPMODE_PRE_START", LONG)
    assert read_road_runner(b"RR\x00\x00") == [RoadRunnerLog(0, {}, {})]
    assert read_road_runner(w.bytes())[0].messages == {"OPMODE_PRE_START": []}


def test_decoding_a_150_s_log_takes_well_under_a_second():
    w = Writer(0)
    w.write("MECANUM_PARAMS", MECANUM, mecanum_params())
    w.write("THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, RR_WHEEL)
    pose = {"timestamp": 0, "x": 1.0, "y": 2.0, "heading": 0.5}
    command = {name: 0.5 for name in COMMAND} | {"timestamp": 0}
    for k in range(15_000):  # 150 s at 100 Hz, poses and commands at 20 Hz
        w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(k * 10_000_000, k, 2 * k, -k))
        if k % 5 == 0:
            w.write("ESTIMATED_POSE", POSE, pose)
            w.write("MECANUM_COMMAND", COMMAND, command)
            w.write("DOUBLES", array(DOUBLE), [1.0, 2.0, 3.0])
    data = w.bytes()
    best = math.inf
    for _ in range(3):
        begin = time.perf_counter()
        (log,) = read_road_runner(data)
        best = min(best, time.perf_counter() - begin)
    assert len(log.messages["THREE_DEAD_WHEEL_INPUTS"]) == 15_000
    assert log.messages["THREE_DEAD_WHEEL_INPUTS"][-1]["par1"]["position"] == 2 * 14_999
    assert best < 0.5, f"decoding took {best:.3f} s"


# ------------------------------------------------------------------------- reader errors


def with_bytes(data: bytes, at: int, new: bytes) -> bytes:
    return data[:at] + new + data[at + len(new) :]


def test_bad_magic_names_the_offset():
    with pytest.raises(ValueError, match=r"bad magic at byte 0: expected 'RR'.*b'RX'"):
        read_road_runner(b"RX\x00\x01")
    with pytest.raises(ValueError, match="bad magic at byte 0"):
        read_road_runner(b"")


def test_unsupported_version_names_the_offset():
    with pytest.raises(ValueError, match="unsupported Road Runner log version 2 at byte 2"):
        read_road_runner(b"RR\x00\x02")
    first = Writer(1)
    first.write("A", INT, 1)
    n = len(first.bytes())
    with pytest.raises(ValueError, match=f"version 7 at byte {n + 2}: expected 0 or 1"):
        read_road_runner(first.bytes() + b"RR\x00\x07")
    with pytest.raises(ValueError, match="file ends inside the header at byte 0"):
        read_road_runner(b"RR\x00")


def test_unknown_entry_type_names_the_offset():
    w = Writer(1)
    w.write("A", INT, 1)
    n = len(w.bytes())
    with pytest.raises(ValueError, match=f"unknown entry type 2 at byte {n}: expected 0"):
        read_road_runner(w.bytes() + struct.pack(">ii", 2, 0))


def test_unknown_schema_tag_names_the_offset():
    w = Writer(1)
    w.write("A", INT, 1)
    n = len(w.bytes())
    entry = struct.pack(">i", 0) + string_bytes("B") + struct.pack(">ii", 7, 8)  # array of tag 8
    with pytest.raises(ValueError, match=f"unknown schema tag 8 at byte {n + 4 + 5 + 4}"):
        read_road_runner(w.bytes() + entry)


def test_message_of_an_undeclared_channel_names_the_offset_and_index():
    w = Writer(1)
    w.write("A", INT, 1)
    n = len(w.bytes())
    with pytest.raises(ValueError, match=f"byte {n} names channel index 1, but only 1 channel"):
        read_road_runner(w.bytes() + struct.pack(">iii", 1, 1, 0))
    with pytest.raises(ValueError, match="channel index -1"):
        read_road_runner(w.bytes() + struct.pack(">iii", 1, -1, 0))


def test_truncated_message_names_the_channel_and_offset():
    data = quickstart_log(samples=SAMPLES_BASIC, extra=False)
    start = len(data) - (8 + 8 + 12 * 4)  # the last INPUTS message
    for cut in (1, 8, 30):
        with pytest.raises(
            ValueError,
            match=f"ends inside a message of channel 'THREE_DEAD_WHEEL_INPUTS' at byte {start}$",
        ):
            read_road_runner(data[:-cut])
    w = Writer(1)
    w.declare("NAME", STRING)
    at = len(w.bytes())
    w.write("NAME", STRING, "hello")
    with pytest.raises(ValueError, match=f"inside a message of channel 'NAME' at byte {at}$"):
        read_road_runner(w.bytes()[:-1])
    w.write("DOUBLES", array(DOUBLE), [1.0, 2.0])
    with pytest.raises(ValueError, match="inside a message of channel 'DOUBLES'"):
        read_road_runner(w.bytes()[:-8])
    with pytest.raises(ValueError, match=f"file ends inside an entry at byte {len(w.bytes())}"):
        read_road_runner(w.bytes() + struct.pack(">i", 1))


def test_truncated_schema_entry_names_the_offset():
    w = Writer(0)
    w.declare("DOUBLES", array(DOUBLE))
    data = w.bytes()
    for cut in (1, 4, 9):  # the padding, the element tag, the array tag
        with pytest.raises(ValueError, match="file ends inside the schema entry at byte 4$"):
            read_road_runner(data[:-cut])


def test_negative_lengths_name_the_offset():
    w = Writer(1)
    w.write("DOUBLES", array(DOUBLE), [1.0])
    data = w.bytes()
    at = len(data) - 12  # the array's length
    with pytest.raises(
        ValueError, match=f"channel 'DOUBLES' at byte {at - 8}: negative length -3 at byte {at}"
    ):
        read_road_runner(with_bytes(data, at, struct.pack(">i", -3)))
    # the channel name's length, in the schema entry at byte 4
    with pytest.raises(ValueError, match="negative length -1 at byte 8 .*channel name"):
        read_road_runner(with_bytes(data, 8, struct.pack(">i", -1)))
    s = Writer(1)
    s.declare("S", struct_(x=INT))
    with pytest.raises(ValueError, match="negative length -2 at byte 17 .*struct field count"):
        read_road_runner(with_bytes(s.bytes(), 17, struct.pack(">i", -2)))


def test_other_malformed_files_are_rejected_with_the_offset():
    v0 = Writer(0)
    v0.declare("DOUBLES", array(DOUBLE))
    data = v0.bytes()
    with pytest.raises(ValueError, match="expected 4 zero padding bytes at byte 27"):
        read_road_runner(data[:-1] + b"\x01")
    twice = Writer(1)
    twice.declare("A", INT)
    n = len(twice.bytes())
    twice.declare("A", INT)
    with pytest.raises(ValueError, match=f"channel 'A' declared a second time at byte {n}"):
        read_road_runner(twice.bytes())
    bad_enum = Writer(1)
    bad_enum.write("E", enum("X", "Y"), "Y")
    with pytest.raises(ValueError, match="channel 'E' at byte .*enum ordinal 2 out of range"):
        read_road_runner(bad_enum.bytes()[:-4] + struct.pack(">i", 2))
    empty = Writer(1)
    empty.declare("S", {})
    with pytest.raises(ValueError, match="empty struct schema at byte 13"):
        read_road_runner(empty.bytes())


# --------------------------------------------------------------------------- the columns


def rr_twist(d0, d1, dp, y0, y1, x):
    """Road Runner's ThreeDeadWheelLocalizer twist (spec section 4), in ticks."""
    dx = (y0 * d1 - y1 * d0) / (y0 - y1)
    dy = x / (y0 - y1) * (d1 - d0) + dp
    dth = (d0 - d1) / (y0 - y1)
    return dx, dy, dth


@pytest.mark.parametrize("wheel", [(-2262.36, 1954.95, 1710.54), (3000.0, -2500.0, -800.0)])
def test_our_pods_reproduce_road_runner_twist(wheel):
    in_per_tick = 0.00265
    data = quickstart_log(
        params=mecanum_params(inPerTick=in_per_tick), wheel=wheel, samples=SAMPLES_BASIC
    )
    pods = road_runner_data(read_road_runner(data)[0]).pods
    left_y, right_y, perp_x = pods
    rng = np.random.default_rng(3)
    for dx, dy, dth in rng.normal(0.0, [2.0, 2.0, 0.3], size=(20, 3)):
        # our encoder model (in), then ticks
        d0 = (dx - left_y * dth) / in_per_tick
        d1 = (dx - right_y * dth) / in_per_tick
        dp = (dy + perp_x * dth) / in_per_tick
        rx, ry, rth = rr_twist(d0, d1, dp, *wheel)
        np.testing.assert_allclose(
            [rx * in_per_tick, ry * in_per_tick, rth], [dx, dy, dth], rtol=1e-9, atol=1e-12
        )


def test_pods_are_the_negated_par_y_and_the_same_perp_x():
    data = quickstart_log(
        params=mecanum_params(inPerTick=0.5), wheel=(-4.0, 6.0, 2.0), samples=SAMPLES_BASIC
    )
    out = road_runner_data(read_road_runner(data)[0])
    assert out.pods == (2.0, -3.0, 1.0)
    assert out.in_per_tick == 0.5


def test_time_and_encoder_columns_are_the_interval_means():
    (log,) = read_road_runner(quickstart_log(samples=SAMPLES_BASIC))
    out = road_runner_data(log)
    # rows: the 2nd and 3rd INPUTS; dt 0.010999 s and 0.02 s; inPerTick 0.002
    np.testing.assert_array_equal(out.columns["t"], [0.010999, 0.030999])
    np.testing.assert_allclose(out.columns["enc_l"], [10 * 0.002 / 0.010999, 30 * 0.002 / 0.02])
    np.testing.assert_allclose(out.columns["enc_r"], [-20 * 0.002 / 0.010999, 0.0])
    np.testing.assert_allclose(out.columns["enc_a"], [5 * 0.002 / 0.010999, -20 * 0.002 / 0.02])
    assert list(out.columns) == ["t", "enc_l", "enc_r", "enc_a"]
    assert all(c.dtype == np.float64 and c.shape == (2,) for c in out.columns.values())


def test_encoder_columns_use_position_not_velocity():
    w = Writer(1)
    w.write("MECANUM_PARAMS", MECANUM, mecanum_params())
    w.write("THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, RR_WHEEL)
    for ts, pos in ((0, 0), (1_000_000_000, 3)):
        message = inputs(ts, pos, pos, pos)
        message["par0"] = {"position": pos, "velocity": 999, "rawPosition": 50, "rawVelocity": 999}
        w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, message)
    out = road_runner_data(read_road_runner(w.bytes())[0])
    np.testing.assert_array_equal(out.columns["enc_l"], [3.0])


def commands_log(k_v: float, commands: list[dict]) -> bytes:
    params = mecanum_params(inPerTick=0.5, kS=1.0, kV=k_v, kA=0.3)
    samples = [(0, 0, 0, 0), (100, 1, 1, 1), (200, 2, 2, 2), (300, 3, 3, 3), (400, 4, 4, 4)]
    return quickstart_log(params=params, samples=samples, commands=commands)


def command(ts: int, voltage: float, lf: float, lb: float, rb: float, rf: float) -> dict:
    return dict(
        timestamp=ts,
        voltage=voltage,
        leftFrontPower=lf,
        leftBackPower=lb,
        rightBackPower=rb,
        rightFrontPower=rf,
    )


def test_wheel_speed_columns_invert_the_feedforward_and_hold_the_last_command():
    # kS 1 V, kV 0.25 per tick/s, inPerTick 0.5: kV/inPerTick = 0.5 V per in/s; radius 2 in
    cmds = [command(150, 10.0, 0.6, 0.3, -0.3, 0.05), command(300, 12.0, -0.5, 0.0, 1.0, 0.1)]
    (log,) = read_road_runner(commands_log(0.25, cmds))
    out = road_runner_data(log, wheel_radius=2.0).columns
    # first command: P = 6, 3, -3, 0.5 V -> v = 10, 4, -4, 0 in/s -> 5, 2, -2, 0 rad/s
    # second command: P = -6, 0, 12, 1.2 V -> v = -10, 0, 22, 0.4 in/s -> -5, 0, 11, 0.2 rad/s
    # rows at 100, 200, 300, 400 ns; wheel order u1..u4 = leftBack, rightBack, leftFront, rightFront
    np.testing.assert_allclose(out["u1"], [0.0, 2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out["u2"], [0.0, -2.0, 11.0, 11.0])
    np.testing.assert_allclose(out["u3"], [0.0, 5.0, -5.0, -5.0])
    np.testing.assert_allclose(out["u4"], [0.0, 0.0, 0.2, 0.2], atol=1e-12)
    assert list(out) == ["t", "enc_l", "enc_r", "enc_a", "u1", "u2", "u3", "u4"]


def test_wheel_columns_are_absent_without_commands_or_without_kv():
    cmds = [command(150, 10.0, 0.6, 0.3, -0.3, 0.05)]
    for data in (commands_log(0.0, cmds), commands_log(-0.25, cmds), commands_log(0.25, [])):
        out = road_runner_data(read_road_runner(data)[0])
        assert not {"u1", "u2", "u3", "u4"} & set(out.columns)
    assert (
        "MECANUM_COMMAND" in road_runner_data(read_road_runner(commands_log(0.0, cmds))[0]).ignored
    )


def test_wheel_order_makes_eq_24_agree_with_road_runner_kinematics():
    # Road Runner's MecanumKinematics.forward on the wheel surface speeds the commands imply
    # equals eq. 24 on u1..u4 with r = wheel radius and L + l = Road Runner's track width.
    cmds = [command(150, 12.0, 0.45, -0.2, 0.7, 0.3)]
    (log,) = read_road_runner(commands_log(0.25, cmds))
    radius, track = 1.5, 7.0
    u = road_runner_data(log, wheel_radius=radius).columns
    wheels = np.array([u[f"u{i}"][1] for i in range(1, 5)])
    lb, rb, lf, rf = wheels * radius  # surface speeds, in/s
    rr = [(lf + lb + rb + rf) / 4, (-lf + lb - rb + rf) / 4, (-lf - lb + rb + rf) / (4 * track)]
    ours = wheel_matrix(RobotGeometry(L=3.0, l=track - 3.0, r=radius)) @ wheels
    np.testing.assert_allclose(ours, rr, rtol=1e-12)
    assert np.all(np.abs(wheels) > 0.1)  # every wheel takes part


def test_reference_columns_go_to_the_row_of_the_reading_before_the_pose():
    samples = [(1000, 0, 0, 0), (2000, 0, 0, 0), (3000, 0, 0, 0), (4000, 0, 0, 0), (5000, 0, 0, 0)]
    poses = [
        {"timestamp": 1001, "x": 1.0, "y": -1.0, "heading": 0.1},  # of reading 0: the start
        {"timestamp": 3000, "x": 2.0, "y": -2.0, "heading": 0.2},  # exactly row 1 (3000)
        {"timestamp": 4500, "x": 3.0, "y": -3.0, "heading": -3.1},  # -> row 2 (4000)
        {"timestamp": 4900, "x": 4.0, "y": -4.0, "heading": 3.1},  # -> row 2 too: the latest wins
        {"timestamp": 9000, "x": 5.0, "y": -5.0, "heading": 0.5},  # -> row 3, the last reading
    ]
    (log,) = read_road_runner(quickstart_log(samples=samples, poses=poses))
    out = road_runner_data(log)
    nan = np.nan
    np.testing.assert_array_equal(out.columns["ref_x"], [nan, 2.0, 4.0, 5.0])
    np.testing.assert_array_equal(out.columns["ref_y"], [nan, -2.0, -4.0, -5.0])
    np.testing.assert_array_equal(out.columns["ref_theta"], [nan, 0.2, 3.1, 0.5])
    assert out.start == (1.0, -1.0, 0.1)


def test_without_poses_there_are_no_reference_columns_and_the_start_is_zero():
    out = road_runner_data(read_road_runner(quickstart_log(samples=SAMPLES_BASIC))[0])
    assert not {"ref_x", "ref_y", "ref_theta"} & set(out.columns)
    assert out.start == (0.0, 0.0, 0.0)


def test_read_and_ignored_channels():
    w = Writer(1)
    w.write("OPMODE_PRE_INIT", LONG, 1)
    w.write("MECANUM_PARAMS", MECANUM, mecanum_params(kV=0.1))
    w.write("THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, RR_WHEEL)
    w.write("TARGET_POSE", POSE, {"timestamp": 1, "x": 0.0, "y": 0.0, "heading": 0.0})
    for ts in (10, 20):
        w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(ts, 0, 0, 0))
    w.write("DRIVE_COMMAND", DRIVE_COMMAND, dict.fromkeys(DRIVE_COMMAND, 0.0) | {"timestamp": 11})
    w.write("MECANUM_COMMAND", COMMAND, command(12, 12.0, 0.1, 0.1, 0.1, 0.1))
    w.write("ESTIMATED_POSE", POSE, {"timestamp": 13, "x": 0.0, "y": 0.0, "heading": 0.0})
    w.declare("OPMODE_POST_STOP", LONG)
    out = road_runner_data(read_road_runner(w.bytes())[0])
    assert out.read == (
        "MECANUM_PARAMS",
        "THREE_DEAD_WHEEL_PARAMS",
        "THREE_DEAD_WHEEL_INPUTS",
        "MECANUM_COMMAND",
        "ESTIMATED_POSE",
    )
    assert out.ignored == ("OPMODE_PRE_INIT", "TARGET_POSE", "DRIVE_COMMAND", "OPMODE_POST_STOP")


# ------------------------------------------------------------------------ columns errors


@pytest.mark.parametrize(
    "missing", ["MECANUM_PARAMS", "THREE_DEAD_WHEEL_PARAMS", "THREE_DEAD_WHEEL_INPUTS"]
)
def test_a_missing_channel_is_named_with_the_channels_present(missing):
    w = Writer(1)
    w.write("OPMODE_PRE_INIT", LONG, 1)
    if missing != "MECANUM_PARAMS":
        w.write("MECANUM_PARAMS", MECANUM, mecanum_params())
    if missing != "THREE_DEAD_WHEEL_PARAMS":
        w.write("THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, RR_WHEEL)
    if missing == "THREE_DEAD_WHEEL_INPUTS":
        w.declare(missing, INPUTS)  # declared, but without a message
    else:
        w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(1, 0, 0, 0))
    present = ", ".join(read_road_runner(w.bytes())[0].schemas)
    with pytest.raises(ValueError, match=f"channel {missing}; channels present: {present}$"):
        road_runner_data(read_road_runner(w.bytes())[0])
    assert "OPMODE_PRE_INIT" in present


@pytest.mark.parametrize("second", [2000, 1500])
def test_inputs_timestamps_must_increase(second):
    w = Writer(1)
    w.write("MECANUM_PARAMS", MECANUM, mecanum_params())
    w.write("THREE_DEAD_WHEEL_PARAMS", WHEEL_PARAMS, RR_WHEEL)
    for ts in (1000, 2000, second, 3000):
        w.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(ts, 0, 0, 0))
    (log,) = read_road_runner(w.bytes())
    with pytest.raises(
        ValueError,
        match=f"THREE_DEAD_WHEEL_INPUTS message 2 has timestamp {second} ns, not after "
        "message 1's 2000 ns",
    ):
        road_runner_data(log)


def test_other_column_errors():
    (log,) = read_road_runner(quickstart_log(samples=SAMPLES_BASIC))
    with pytest.raises(ValueError, match="wheel_radius must be a positive"):
        road_runner_data(log, wheel_radius=0.0)
    renamed = Writer(1)
    renamed.write("MECANUM_PARAMS", MECANUM, mecanum_params())
    renamed.write("THREE_DEAD_WHEEL_PARAMS", struct_(par0YTicks=DOUBLE), {"par0YTicks": 1.0})
    renamed.write("THREE_DEAD_WHEEL_INPUTS", INPUTS, inputs(1, 0, 0, 0))
    with pytest.raises(ValueError, match="THREE_DEAD_WHEEL_PARAMS has no field par1YTicks"):
        road_runner_data(read_road_runner(renamed.bytes())[0])
    zero = quickstart_log(params=mecanum_params(inPerTick=0.0), samples=SAMPLES_BASIC)
    with pytest.raises(ValueError, match="inPerTick must be finite and nonzero"):
        road_runner_data(read_road_runner(zero)[0])
