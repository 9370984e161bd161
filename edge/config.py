"""The cell's one configuration file (TOML), validated whole at start.

Every key has a documented default (the dataclasses below are the single
source: `cell.toml` at the repository root is rendered from them by
``render_example()``). A bad value, an unknown key or a wrong type is refused
at start with the key named, as ``ConfigError`` (code ``config_invalid``); the
daemon then exits with status 78 (EX_CONFIG) so systemd does not restart it
forever (``RestartPreventExitStatus=78``).

Fault codes: ``config_invalid``, ``config_unreadable``.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from edge.errors import EdgeError

EXIT_CONFIG = 78  # sysexits.h EX_CONFIG
MAX_INPUT_SPAN = 2000  # discrete inputs one FC2 request may read (the Modbus specification's limit)
# systemd/edge-cell.service gives the start TimeoutStartSec=90: the I/O and MCU wait, the journal's recovery
# and the model's load must fit inside it, or the unit kills the start instead of the daemon exiting 1.
UNIT_START_LIMIT_S = 75.0


class ConfigError(EdgeError):
    """The configuration cannot be used; the message names the key."""


def _opt(default: Any, doc: str, *, lo: float | None = None, hi: float | None = None,
         choices: tuple | None = None) -> Any:
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices}
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class CellSection:
    name: str = _opt("cell-1", "name of this cell in logs and on the line")
    state_dir: str = _opt("/var/lib/edge-cell", "where the journal and the bundles live (systemd StateDirectory); an absolute path, as every path here")
    tick_hz: float = _opt(50.0, "main loop rate: interlocks are polled at this rate (at least 50 Hz)", lo=50.0, hi=1000.0)
    startup_timeout_s: float = _opt(30.0, "how long to wait for the I/O and the MCU at start before exiting 1 (at most "
                                    f"{UNIT_START_LIMIT_S:g} s: the systemd unit's TimeoutStartSec=90 must outlast it)",
                                    lo=0.5, hi=UNIT_START_LIMIT_S)
    reset_timeout_s: float = _opt(5.0, "after reset is pressed: the MCU's handshake and fault clear must finish within this", lo=0.5, hi=60.0)
    cut_deadline_factor: float = _opt(1.5, "a cut faults (cut_stalled) when it runs past this times the job's planned duration ...", lo=1.0, hi=10.0)
    cut_deadline_margin_s: float = _opt(5.0, "... plus this", lo=0.0, hi=600.0)
    fixture_check_timeout_s: float = _opt(2.0, "after start: how long the fixture may take to report clamped", lo=0.0, hi=60.0)
    push_out_timeout_s: float = _opt(6.0, "push rod: time allowed to reach each limit switch", lo=0.1, hi=120.0)
    capture_plan_timeout_s: float = _opt(20.0, "capture + segmentation + planning must finish within this", lo=0.5, hi=600.0)


@dataclass(frozen=True)
class CameraSection:
    kind: str = _opt("kinect", "camera: kinect, replay, synthetic (edge.camera) or sim (the simulated cell's)",
                     choices=("kinect", "replay", "synthetic", "sim"))
    options: dict = _opt({}, "keyword options passed to the camera (see edge/camera)")


@dataclass(frozen=True)
class SegmenterSection:
    source: str = _opt("model", "model = the ONNX segmenter; truth = the bundle's truth/ masks (tests, simulation)",
                       choices=("model", "truth"))
    model_path: str = _opt("", "ONNX model file, an absolute path (e.g. one made by `edge finetune`, which records in it how "
                                "far the spine's ends are carried on for its plant: edge/segment/spine_ends.py); empty = the "
                                "shipped default model")
    expected_sha256: str = _opt("", "refuse a model_path whose SHA-256 differs; empty = the hash in <model_path>.sha256 "
                                "beside it (a model without either is refused)")
    intra_op_threads: int = _opt(2, "onnxruntime intra-op threads", lo=1, hi=64)
    min_rib_confidence: float = _opt(0.95, "refuse masks whose ribs the model is less sure of (mean probability; "
                                     "0 = no gate; the default is set for the shipped model)", lo=0.0, hi=1.0)
    min_spine_confidence: float = _opt(0.88, "the same for the spine", lo=0.0, hi=1.0)
    refine_edges: bool = _opt(True, "move the masks' boundaries onto the colour image's edges (guided filter, "
                              "edge.segment.refine); false = the network's own boundaries, resized")
    flips: int = _opt(2, "average the segment pass over its mirror images where the ribs and spine are: 1 = none, "
                      "2 = mirrored in u, 4 = in u, v and both (each flip one more pass of the network on that window)",
                      choices=(1, 2, 4))
    spine_pass: str = _opt("auto", "look again at the spine band with a strip network (spine_model_path, else the shipped "
                           "models/spine_strip.onnx; edge.segment.spine_pass) and weigh its verdict with the segment pass's "
                           "there: auto = with the shipped segment model, or with a spine_model_path; on = with any model; "
                           "off = never", choices=("auto", "on", "off"))
    spine_model_path: str = _opt("", "the spine pass's strip network: the spine_strip.onnx that edge finetune writes beside "
                                 "its model.onnx, refused unless its SHA-256 is the one in <spine_model_path>.sha256; "
                                 "empty = the shipped one")
    use_depth: bool = _opt(True, "take the carcass's outline from its height above the table (depth.png and the camera's "
                           "intrinsics, edge.segment.height); false = the network's outline alone, and no length for the "
                           "spine's ends that a model from edge finetune carries")


@dataclass(frozen=True)
class PlannerSection:
    save_overlay: bool = _opt(True, "write cycle_NNNNNN_overlay.png (regions, key points, curves; a cycle not planned: "
                               "its regions and its fault code) beside each cycle's bundle folder")


@dataclass(frozen=True)
class MotionSection:
    spacing_mm: float = _opt(2.0, "curves are resampled at this spacing along their length", lo=0.2, hi=50.0)
    smooth_window: int = _opt(5, "moving-average window (points, odd); 1 = no smoothing", lo=1, hi=51)
    smooth_tolerance_mm: float = _opt(0.3, "smoothing never moves a point further than this from the planned curve", lo=0.0, hi=5.0)
    table_z_mm: float = _opt(0.0, "height of the cutting table plane in the base frame")
    table_clearance_mm: float = _opt(2.0, "the saw never goes below table_z_mm + this", lo=0.0, hi=50.0)
    cut_height_mm: float = _opt(3.0, "saw tip height above the table while cutting (>= table_clearance_mm)", lo=0.0, hi=200.0)
    safe_z_mm: float = _opt(160.0, "approach / retract height between curves (absolute, base frame): above the "
                            "tallest carcass (125 mm) by surface_margin_mm and a little")
    surface_margin_mm: float = _opt(30.0, "safe_z_mm must clear the highest carcass point by this", lo=0.0, hi=500.0)
    plunge_clearance_mm: float = _opt(10.0, "the plunge at plunge feed starts this far above the curve's highest point", lo=0.0, hi=200.0)
    rapid_feed_mm_s: float = _opt(250.0, "feed for approach moves above the carcass", lo=0.1)
    plunge_feed_mm_s: float = _opt(60.0, "feed for the plunge into the meat, saw on", lo=0.1)
    retract_feed_mm_s: float = _opt(150.0, "feed for the retract out of the meat, saw on (up through its own kerf)", lo=0.1)
    cut_feed_mm_s: float = _opt(120.0, "feed along a curve with the saw on", lo=0.1)
    max_feed_mm_s: float = _opt(250.0, "no segment may be faster than this", lo=0.1)
    max_cut_feed_mm_s: float = _opt(150.0, "no segment with the saw on may be faster than this", lo=0.1)
    park_x_mm: float = _opt(1200.0, "where the gantry waits after the last curve (clear of the push rod)")
    park_y_mm: float = _opt(300.0, "")
    x_min_mm: float = _opt(0.0, "soft limits of the axes (the MCU's own, from the handshake, are checked too)")
    x_max_mm: float = _opt(2600.0, "")
    y_min_mm: float = _opt(0.0, "")
    y_max_mm: float = _opt(1600.0, "")
    z_min_mm: float = _opt(0.0, "")
    z_max_mm: float = _opt(400.0, "")
    max_segments: int = _opt(20000, "a job with more segments than this is refused", lo=10)


@dataclass(frozen=True)
class McuSection:
    port: str = _opt("/dev/ttyUSB0", "serial port of the motion MCU (any pyserial URL: a device, a pty, socket://)")
    baudrate: int = _opt(115200, "serial baud rate", lo=1200, hi=4_000_000)
    heartbeat_s: float = _opt(0.2, "host heartbeat period (the MCU stops when it goes silent)", lo=0.01, hi=10.0)
    ack_timeout_s: float = _opt(0.1, "retransmit a frame not acknowledged within this", lo=0.005, hi=10.0)
    clear_timeout_s: float = _opt(2.0, "the operator's reset: the MCU must answer CLEAR as idle within this", lo=0.1, hi=30.0)


@dataclass(frozen=True)
class ModbusInputs:
    start: int = _opt(0, "discrete input: start button (1 = pressed)", lo=0, hi=65535)
    reset: int = _opt(1, "discrete input: reset button (1 = pressed)", lo=0, hi=65535)
    estop_ok: int = _opt(2, "discrete input: e-stop circuit healthy (1 = safe)", lo=0, hi=65535)
    guard_closed: int = _opt(3, "discrete input: guard door closed (1 = safe)", lo=0, hi=65535)
    fixture_clamped: int = _opt(4, "discrete input: carcass clamped in the fixture", lo=0, hi=65535)
    push_rod_retracted: int = _opt(5, "discrete input: push rod retracted limit switch", lo=0, hi=65535)
    push_rod_extended: int = _opt(6, "discrete input: push rod extended limit switch", lo=0, hi=65535)


@dataclass(frozen=True)
class ModbusOutputs:
    push_rod_extend: int = _opt(0, "coil: push rod valve (1 = extend)", lo=0, hi=65535)
    light_green: int = _opt(1, "coil: stack light green", lo=0, hi=65535)
    light_amber: int = _opt(2, "coil: stack light amber", lo=0, hi=65535)
    light_red: int = _opt(3, "coil: stack light red", lo=0, hi=65535)
    cell_ready: int = _opt(4, "coil: to the line, cell ready for a carcass", lo=0, hi=65535)
    cell_busy: int = _opt(5, "coil: to the line, cycle running", lo=0, hi=65535)
    cell_fault: int = _opt(6, "coil: to the line, cell in fault", lo=0, hi=65535)


@dataclass(frozen=True)
class ModbusRegisters:
    io_heartbeat: int = _opt(0, "input register: the I/O side's heartbeat counter (must keep changing)", lo=0, hi=65535)
    pc_heartbeat: int = _opt(0, "holding register: our heartbeat counter, written to the I/O side", lo=0, hi=65535)


@dataclass(frozen=True)
class ModbusStatus:
    enabled: bool = _opt(True, "serve the read-only status map to the line (docs/MODBUS.md)")
    host: str = _opt("0.0.0.0", "address the status server listens on")
    port: int = _opt(1502, "TCP port of the status server", lo=1, hi=65535)
    device_id: int = _opt(1, "unit id of the status server", lo=0, hi=255)


@dataclass(frozen=True)
class ModbusSection:
    host: str = _opt("192.168.0.10", "the I/O device (PLC or remote I/O) the interlocks are wired to")
    port: int = _opt(502, "its Modbus TCP port", lo=1, hi=65535)
    device_id: int = _opt(1, "its unit id", lo=0, hi=255)
    timeout_s: float = _opt(0.1, "request timeout; a silent peer is a fault after timeout_s", lo=0.005, hi=5.0)
    debounce_ms: float = _opt(30.0, "an input must be stable this long to count (unsafe edges count at once)", lo=0.0, hi=1000.0)
    heartbeat_timeout_s: float = _opt(1.0, "the I/O side's heartbeat must change within this", lo=0.05, hi=60.0)
    heartbeat_period_s: float = _opt(0.1, "how often we bump our own heartbeat counter", lo=0.01, hi=10.0)
    inputs: ModbusInputs = field(default_factory=ModbusInputs, metadata={"doc": "discrete inputs (FC2), 0-based"})
    outputs: ModbusOutputs = field(default_factory=ModbusOutputs, metadata={"doc": "coils (FC1/FC15), 0-based"})
    registers: ModbusRegisters = field(default_factory=ModbusRegisters, metadata={"doc": "heartbeat registers, 0-based"})
    status: ModbusStatus = field(default_factory=ModbusStatus, metadata={"doc": "our own read-only status server"})


@dataclass(frozen=True)
class JournalSection:
    path: str = _opt("", "SQLite cycle journal (an absolute path); empty = <state_dir>/journal.sqlite")
    keep_cycles: int = _opt(2000, "keep the bundles (images, overlay) and the journal's plan and job JSON of at most "
                            "this many recent cycles; older bundles are removed, older cycles keep their journal row, "
                            "states, acks and faults", lo=1, hi=10_000_000)
    max_bundle_mb: float = _opt(10000.0, "and at most this many MB of bundles in all (the oldest go first)", lo=1.0)
    min_free_mb: float = _opt(1000.0, "fault disk_low at start and before a cycle when the state directory's volume has less free", lo=0.0)
    write_reserve_mb: float = _opt(100.0, "journal writes are refused (journal_failed) below this much free space, "
                                   "leaving the rest to the system", lo=0.0)


@dataclass(frozen=True)
class LoggingSection:
    level: str = _opt("info", "debug, info, warning or error", choices=("debug", "info", "warning", "error"))
    format: str = _opt("auto", "auto = JSON lines when stderr is not a terminal (journald), key=value on a terminal",
                       choices=("auto", "json", "console"))


@dataclass(frozen=True)
class SimulateSection:
    time_scale: float = _opt(4.0, "simulated time runs this many times faster (MCU and plant); 1 = real time; above ~4 the unscaled 115200 baud line, not the machine, sets the pace", lo=0.01, hi=1000.0)
    push_rod_travel_s: float = _opt(1.5, "simulated push rod travel time, each way (before time_scale)", lo=0.0, hi=60.0)
    clamp_s: float = _opt(0.5, "simulated fixture clamp time", lo=0.0, hi=60.0)
    operator_delay_s: float = _opt(1.0, "simulated operator: pause before pressing a button", lo=0.0, hi=60.0)
    cycle_timeout_s: float = _opt(300.0, "give up on a simulated cycle after this (wall clock)", lo=1.0, hi=3600.0)
    mcu_baud: int = _opt(115200, "line rate the simulated MCU paces its serial line at (0 = unpaced)", lo=0, hi=4_000_000)
    free_mb_file: str = _opt("", "the simulated cell's disk: read the state volume's free MB from this file "
                             "(empty = the real file system; never set on a real cell)")


@dataclass(frozen=True)
class CellConfig:
    cell: CellSection = field(default_factory=CellSection)
    camera: CameraSection = field(default_factory=CameraSection)
    segmenter: SegmenterSection = field(default_factory=SegmenterSection)
    planner: PlannerSection = field(default_factory=PlannerSection)
    motion: MotionSection = field(default_factory=MotionSection)
    mcu: McuSection = field(default_factory=McuSection)
    modbus: ModbusSection = field(default_factory=ModbusSection)
    journal: JournalSection = field(default_factory=JournalSection)
    logging: LoggingSection = field(default_factory=LoggingSection)
    simulate: SimulateSection = field(default_factory=SimulateSection)

    @property
    def journal_path(self) -> Path:
        return Path(self.journal.path) if self.journal.path else Path(self.cell.state_dir) / "journal.sqlite"

    @property
    def bundle_root(self) -> Path:
        return Path(self.cell.state_dir) / "bundles"


# ---------------------------------------------------------------- loading


def _check_value(key: str, value: Any, typ: Any, meta: dict) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError("config_invalid", f"{key}: must be true or false, got {value!r}")
    elif typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError("config_invalid", f"{key}: must be an integer, got {value!r}")
    elif typ is float:
        try:  # an integer of 400 digits is a number no float holds
            finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(float(value))
        except OverflowError:
            finite = False
        if not finite:
            raise ConfigError("config_invalid", f"{key}: must be a finite number, got {str(value)[:40]}")
        value = float(value)
    elif typ is str:
        if not isinstance(value, str):
            raise ConfigError("config_invalid", f"{key}: must be a string, got {value!r}")
        if "\0" in value:  # no path or name holds one; the OS would refuse it later, as a traceback
            raise ConfigError("config_invalid", f"{key}: must not contain a NUL character")
    elif typ is dict:
        if not isinstance(value, dict):
            raise ConfigError("config_invalid", f"{key}: must be a table, got {value!r}")
        return value
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError("config_invalid", f"{key}: must be one of {', '.join(map(str, choices))}, got {value!r}")
    if lo is not None and value < lo:
        raise ConfigError("config_invalid", f"{key}: must be >= {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ConfigError("config_invalid", f"{key}: must be <= {hi}, got {value!r}")
    return value


def _checked(cls: type, data: dict, prefix: str) -> dict[str, Any]:
    """The keys of ``data`` given for section ``cls``, each checked (a nested section: a table, built
    and checked in turn, or one already built, taken as it is)."""
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    for name in data:
        if name not in known:
            near = difflib.get_close_matches(str(name), list(known), n=1)
            hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
            raise ConfigError("config_invalid", f"{prefix}{name}: unknown key{hint}")
    values = {}
    for name, f in known.items():
        if name not in data:
            continue
        key, typ, value = prefix + name, hints[name], data[name]
        if is_dataclass(typ):
            values[name] = value if isinstance(value, typ) else _build(typ, value, key + ".")
        else:
            values[name] = _check_value(key, value, typ, dict(f.metadata))
    return values


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError("config_invalid", f"{prefix or 'top level'}: must be a table, got {data!r}")
    return cls(**_checked(cls, data, prefix))


def _cross_checks(cfg: CellConfig) -> None:
    m = cfg.motion

    def bad(key: str, why: str) -> None:
        raise ConfigError("config_invalid", f"{key}: {why}")

    for key, value in (("cell.state_dir", cfg.cell.state_dir), ("mcu.port", cfg.mcu.port),
                       ("modbus.host", cfg.modbus.host), ("modbus.status.host", cfg.modbus.status.host),
                       ("cell.name", cfg.cell.name)):
        if not value.strip():
            bad(key, "must not be empty")
    if cfg.journal.path and not cfg.journal.path.strip():  # empty means the default; blanks would be a file named so
        bad("journal.path", "must be empty (the default) or a path, not blanks")
    for key, value in (("cell.state_dir", cfg.cell.state_dir), ("journal.path", cfg.journal.path),
                       ("segmenter.model_path", cfg.segmenter.model_path),
                       ("segmenter.spine_model_path", cfg.segmenter.spine_model_path)):
        if value.strip() and not Path(value).is_absolute():  # systemd starts the daemon in /, a check by hand elsewhere
            bad(key, f"{value!r} must be an absolute path: a relative one names another file for each working "
                "directory (the service's is /)")
    if m.cut_height_mm < m.table_clearance_mm:
        bad("motion.cut_height_mm", f"{m.cut_height_mm} is below motion.table_clearance_mm {m.table_clearance_mm}")
    for axis in "xyz":
        lo, hi = getattr(m, f"{axis}_min_mm"), getattr(m, f"{axis}_max_mm")
        if lo >= hi:
            bad(f"motion.{axis}_min_mm", f"{lo} must be below motion.{axis}_max_mm {hi}")
    if not m.z_min_mm <= m.safe_z_mm <= m.z_max_mm:
        bad("motion.safe_z_mm", f"{m.safe_z_mm} is outside the z soft limits [{m.z_min_mm}, {m.z_max_mm}]")
    if m.safe_z_mm <= m.table_z_mm + m.cut_height_mm:
        bad("motion.safe_z_mm", "must be above the cutting height")
    for axis in "xy":
        park, lo, hi = getattr(m, f"park_{axis}_mm"), getattr(m, f"{axis}_min_mm"), getattr(m, f"{axis}_max_mm")
        if not lo <= park <= hi:
            bad(f"motion.park_{axis}_mm", f"{park}: the park position is outside the {axis} soft limits [{lo}, {hi}]")
    if m.smooth_window % 2 == 0:
        bad("motion.smooth_window", f"must be odd, got {m.smooth_window}")
    for name in ("rapid_feed_mm_s", "plunge_feed_mm_s", "retract_feed_mm_s", "cut_feed_mm_s"):
        if getattr(m, name) > m.max_feed_mm_s:
            bad(f"motion.{name}", f"exceeds motion.max_feed_mm_s {m.max_feed_mm_s}")
    for name in ("plunge_feed_mm_s", "retract_feed_mm_s", "cut_feed_mm_s"):
        if getattr(m, name) > m.max_cut_feed_mm_s:
            bad(f"motion.{name}", f"exceeds motion.max_cut_feed_mm_s {m.max_cut_feed_mm_s}")
    for group in ("inputs", "outputs"):
        section = getattr(cfg.modbus, group)
        seen: dict[int, str] = {}
        for f in fields(section):
            addr = getattr(section, f.name)
            if addr in seen:
                bad(f"modbus.{group}.{f.name}", f"address {addr} already used by modbus.{group}.{seen[addr]}")
            seen[addr] = f.name
    inputs = {f.name: getattr(cfg.modbus.inputs, f.name) for f in fields(cfg.modbus.inputs)}
    first, last = min(inputs, key=inputs.get), max(inputs, key=inputs.get)
    if inputs[last] - inputs[first] + 1 > MAX_INPUT_SPAN:  # they are read in one request (FC2)
        bad(f"modbus.inputs.{last}", f"address {inputs[last]} is {inputs[last] - inputs[first]} past "
            f"modbus.inputs.{first} {inputs[first]}: the inputs are read in one request of at most "
            f"{MAX_INPUT_SPAN} bits")
    if cfg.mcu.clear_timeout_s >= cfg.cell.reset_timeout_s:
        bad("mcu.clear_timeout_s", f"{cfg.mcu.clear_timeout_s} must be below cell.reset_timeout_s {cfg.cell.reset_timeout_s}")
    if cfg.journal.write_reserve_mb > cfg.journal.min_free_mb:
        bad("journal.write_reserve_mb", f"{cfg.journal.write_reserve_mb} is above journal.min_free_mb {cfg.journal.min_free_mb}")
    if cfg.modbus.heartbeat_timeout_s <= 2 * cfg.modbus.heartbeat_period_s:
        bad("modbus.heartbeat_timeout_s", "must be more than twice modbus.heartbeat_period_s")
    _check_model(cfg.segmenter, bad)


def _check_model(seg: SegmenterSection, bad) -> None:
    """A configured model file must exist and be the file its hash names (the key or the sidecar)."""
    if seg.expected_sha256 and not seg.model_path:
        bad("segmenter.expected_sha256", "is only for segmenter.model_path (the shipped model's hash is built in)")
    if seg.spine_model_path and seg.spine_pass == "off":
        bad("segmenter.spine_model_path", "names a strip network for the spine pass, which segmenter.spine_pass turns off")
    if seg.source != "model":
        return
    from edge.segment.errors import SegmentError
    from edge.segment.model_file import read_verified

    if seg.spine_model_path:
        try:
            read_verified(*configured_spine_model(seg))
        except SegmentError as exc:
            bad("segmenter.spine_model_path", exc.message)
    if not seg.model_path:
        return
    try:
        read_verified(seg.model_path, expected_model_sha256(seg))
    except SegmentError as exc:
        explicit = seg.expected_sha256 and exc.code == "model_hash_mismatch"
        bad("segmenter.expected_sha256" if explicit else "segmenter.model_path", exc.message)


def expected_model_sha256(seg: SegmenterSection) -> str | None:
    """The SHA-256 the configured model must have (None: the shipped model, which carries its own)."""
    if not seg.model_path:
        return None
    from edge.segment.model_file import read_sidecar

    return seg.expected_sha256 or read_sidecar(seg.model_path)


def configured_spine_model(seg: SegmenterSection) -> tuple[str, str] | None:
    """(spine_model_path, the SHA-256 its sidecar records), or None for the shipped strip network."""
    if not seg.spine_model_path:
        return None
    from edge.segment.model_file import read_sidecar

    return seg.spine_model_path, read_sidecar(seg.spine_model_path)


def config_from_dict(data: dict[str, Any]) -> CellConfig:
    cfg = _build(CellConfig, data, "")
    _cross_checks(cfg)
    return cfg


def load_config(path: str | Path) -> CellConfig:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError("config_unreadable", f"{path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:  # TOML is UTF-8: an exit 78, not a restart loop
        raise ConfigError("config_unreadable", f"{path}: not UTF-8 text (byte {exc.start}): save it as UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config_invalid", f"{path}: not valid TOML: {exc}{_line_of(text, str(exc))}") from exc
    except RecursionError:  # arrays or tables nested hundreds deep: no cell.toml is
        raise ConfigError("config_invalid", f"{path}: not valid TOML: nested too deep") from None
    return config_from_dict(data)


def _line_of(text: str, message: str) -> str:
    """The line tomllib names ("at line N"), quoted, so that the key in it is named too."""
    m = re.search(r"at line (\d+)", message)
    lines = text.splitlines()
    if not m or not 1 <= int(m.group(1)) <= len(lines):
        return ""
    return f": {lines[int(m.group(1)) - 1].strip()[:80]!r}"


def with_overrides(cfg: CellConfig, **sections: dict[str, Any]) -> CellConfig:
    """A copy with some keys of some sections replaced (for tests and the simulator)."""
    out = cfg
    for name, changes in sections.items():  # each value as strictly as the file's
        section = getattr(out, name)
        out = replace(out, **{name: replace(section, **_checked(type(section), changes, f"{name}."))})
    _cross_checks(out)
    return out


# ---------------------------------------------------------------- the example file


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):  # a TOML basic string: backslash, quote and every control character escaped
        return '"' + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or c == "\x7f" else c)
                             for c in v) + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return str(v)


def _toml_key(k: str) -> str:
    """A bare key where TOML allows one, else a quoted key."""
    return k if k and all(c.isascii() and (c.isalnum() or c in "-_") for c in k) else _toml_value(k)


def _render(obj: Any, table: str, out: list[str]) -> None:
    nested = []
    out.append(f"[{table}]")
    for f in fields(obj):
        v = getattr(obj, f.name)
        doc = f.metadata.get("doc", "")
        if is_dataclass(v) or isinstance(v, dict):
            nested.append((f, v))
            continue
        if doc:
            out.append(f"# {doc}")
        out.append(f"{f.name} = {_toml_value(v)}")
    for f, v in nested:
        out.append("")
        out.append(f"# {f.metadata.get('doc', '')}")
        if isinstance(v, dict):
            out.append(f"[{table}.{f.name}]")
            out.extend(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items())
        else:
            _render(v, f"{table}.{f.name}", out)


def render_example(cfg: CellConfig | None = None) -> str:
    cfg = cfg or CellConfig()
    out = ["# The cell's configuration: every key with its default (rendered from edge/config.py).",
           "# `edge run --config cell.toml`. A bad value is refused at start, naming the key (exit 78).", ""]
    for f in fields(cfg):
        _render(getattr(cfg, f.name), f.name, out)
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # python -m edge.config > cell.toml
    print(render_example(), end="")
