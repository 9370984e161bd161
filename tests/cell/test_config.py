"""The cell's TOML config: defaults, the example file, refusals that name the key."""

from __future__ import annotations

import subprocess
import sys

import pytest

from edge.config import EXIT_CONFIG, CellConfig, ConfigError, config_from_dict, load_config, render_example

from ..conftest import REPO


def test_example_file_is_the_defaults_and_documents_every_key():
    text = (REPO / "cell.toml").read_text()
    assert text == render_example(), "cell.toml is stale: python -m edge.config > cell.toml"
    assert load_config(REPO / "cell.toml") == CellConfig()


def test_rendered_config_round_trips(tmp_path):
    cfg = config_from_dict({"camera": {"kind": "sim", "options": {"source": "x", "fail_at": [2, 3]}},
                            "modbus": {"port": 1502, "status": {"port": 1503}}})
    p = tmp_path / "c.toml"
    p.write_text(render_example(cfg))
    assert load_config(p) == cfg


def test_any_accepted_string_renders_as_toml_that_reads_back(tmp_path):
    """edge simulate writes its daemon's config with render_example: a value load_config accepted (a control
    character, a quote, a key TOML cannot leave bare, an inline table) must come back the same, not as a
    file the daemon refuses (before: a newline in a string made the daemon exit 78 for ever)."""
    cfg = config_from_dict({"cell": {"name": 'line\nbreak\ttab "q" \\ \x07\x7f \u00e4'},
                            "camera": {"kind": "replay", "options": {"folder": "a\rb", "odd key.x": 1,
                                                                      "nested": {"k": "v\n"}}}})
    p = tmp_path / "c.toml"
    p.write_text(render_example(cfg))
    assert load_config(p) == cfg


@pytest.mark.parametrize("data, key", [
    ({"modbus": {"port": 70000}}, "modbus.port"),
    ({"modbus": {"inputs": {"start": "zero"}}}, "modbus.inputs.start"),
    ({"modbus": {"inputs": {"reset": 0}}}, "modbus.inputs.reset"),  # same address as start
    ({"cell": {"tick_hz": 20}}, "cell.tick_hz"),
    ({"cell": {"tikc_hz": 50}}, "cell.tikc_hz"),
    ({"motion": {"cut_height_mm": 1.0, "table_clearance_mm": 2.0}}, "motion.cut_height_mm"),
    ({"motion": {"x_min_mm": 10.0, "x_max_mm": 5.0}}, "motion.x_min_mm"),
    ({"motion": {"smooth_window": 4}}, "motion.smooth_window"),
    ({"motion": {"cut_feed_mm_s": 500.0}}, "motion.cut_feed_mm_s"),
    ({"segmenter": {"source": "magic"}}, "segmenter.source"),
    ({"logging": {"level": True}}, "logging.level"),
    ({"planner": {"save_overlay": 1}}, "planner.save_overlay"),
    ({"mcu": {"baudrate": 1.5}}, "mcu.baudrate"),
    ({"motion": {"spacing_mm": float("nan")}}, "motion.spacing_mm"),
    ({"modbus": []}, "modbus"),
    ({"journal": {"write_reserve_mb": 500.0, "min_free_mb": 100.0}}, "journal.write_reserve_mb"),
    ({"journal": {"keep_cycles": 0}}, "journal.keep_cycles"),
    ({"journal": {"keep_cycles": 10 ** 20}}, "journal.keep_cycles"),  # before: the journal writer wedged on it
    ({"cell": {"cut_deadline_factor": 0.5}}, "cell.cut_deadline_factor"),
    ({"cell": {"reset_timeout_s": 0.0}}, "cell.reset_timeout_s"),
    ({"mcu": {"poll_s": 0.004}}, "mcu.poll_s"),  # gone: a tick never waits on the serial line
    ({"motion": {"rapid_feed_mm_s": 10 ** 400}}, "motion.rapid_feed_mm_s"),  # no float holds it
    ({"mcu": {"port": ""}}, "mcu.port"),  # before: accepted, then exit 1 and restarted for ever
    ({"modbus": {"host": " "}}, "modbus.host"),
    ({"modbus": {"status": {"host": ""}}}, "modbus.status.host"),
    ({"cell": {"state_dir": ""}}, "cell.state_dir"),
    ({"cell": {"state_dir": "/var/lib/a\0b"}}, "cell.state_dir"),  # before: ValueError traceback, exit 1
    ({"segmenter": {"model_path": "a\0b"}}, "segmenter.model_path"),
    ({"journal": {"path": "  "}}, "journal.path"),  # before: a journal file named by the blanks, in the cwd
    ({"cell": {"state_dir": "var/state"}}, "cell.state_dir"),  # relative: another folder in each working directory
    ({"journal": {"path": "journal.sqlite"}}, "journal.path"),
    ({"segmenter": {"model_path": "m.onnx"}}, "segmenter.model_path"),
    ({"segmenter": {"spine_model_path": "models/s.onnx"}}, "segmenter.spine_model_path"),
    ({"cell": {"name": " "}}, "cell.name"),
    ({"motion": {"safe_z_mm": 2.0, "cut_height_mm": 3.0}}, "motion.safe_z_mm"),  # travel at the cutting height
    ({"mcu": {"clear_timeout_s": 5.0}, "cell": {"reset_timeout_s": 5.0}}, "mcu.clear_timeout_s"),
    ({"modbus": {"heartbeat_timeout_s": 0.2, "heartbeat_period_s": 0.1}}, "modbus.heartbeat_timeout_s"),
    ({"modbus": {"inputs": {"start": 2500}}}, "modbus.inputs.start"),  # before: every poll refused, modbus_lost
    ({"cell": {"startup_timeout_s": 120.0}}, "cell.startup_timeout_s"),  # past the unit's TimeoutStartSec
    ({"motion": {"park_y_mm": -50.0}}, "motion.park_y_mm"),  # before: named as motion.park_x_mm
])
def test_bad_values_are_refused_naming_the_key(data, key):
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    assert e.value.code == "config_invalid"
    assert e.value.message.startswith(key), e.value.message


def test_an_unknown_key_names_the_nearest_known_one():
    with pytest.raises(ConfigError, match=r"cell.tikc_hz: unknown key \(did you mean cell.tick_hz\?\)"):
        config_from_dict({"cell": {"tikc_hz": 50}})
    with pytest.raises(ConfigError) as e:
        config_from_dict({"cell": {"zzzz": 50}})
    assert e.value.message == "cell.zzzz: unknown key"


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[cell\nname=1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError) as e:
        load_config(tmp_path / "absent.toml")
    assert e.value.code == "config_unreadable"
    dup = tmp_path / "dup.toml"
    dup.write_text('[cell]\nname = "a"\nname = "b"\n')
    with pytest.raises(ConfigError, match="line 3.*name = ") as e:  # the line, so the key, is named
        load_config(dup)
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes('[cell]\nname = "Zelle-\u00e4"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="not UTF-8") as e:
        load_config(latin1)
    assert e.value.code == "config_unreadable"  # exit 78: systemd does not restart it
    deep = tmp_path / "deep.toml"
    deep.write_text("[camera.options]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="nested too deep") as e:  # before: RecursionError, exit 1
        load_config(deep)
    assert e.value.code == "config_invalid"


def test_edge_run_exits_78_on_a_bad_config(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[modbus]\nport = 0\n")
    r = subprocess.run([sys.executable, "-m", "edge", "run", "--config", str(p)], capture_output=True, text=True, timeout=60)
    assert r.returncode == EXIT_CONFIG, r.stderr
    assert f"{p}: modbus.port" in r.stderr  # the file and the key
