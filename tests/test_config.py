"""Tests of the config layer: defaults, reference and starter files, round trip, overrides, errors."""

import dataclasses
import doctest
import hashlib
from pathlib import Path

import pytest

import kalnav_cli.config as config_package
from kalnav_cli.config import (
    DEFAULT_CONFIG_PATH, FailureConfig, FilterConfig, InitialConfig, InputConfig, NavFrameConfig, ProcessNoiseConfig,
    SensorConfig, VehicleConfig, ZuptConfig, load_config, reference_toml, starter_toml,
)
from kalnav_cli.config import schema, toml_text
from kalnav_cli.errors import ConfigError
from kalnav_cli.models.registry import SENSOR_TYPES

REPO = Path(__file__).resolve().parents[1]
REFERENCE_PATH = REPO / "configs" / "reference.toml"

ENCODER = '[sensors.enc]\ntype = "encoder"\n'
DR_INPUT = '[inputs.dr]\nmatch = "dr*.csv"\ntime_column = "t"\n'


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def config_error(path, overrides=()) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path, overrides)
    return str(info.value)


# --- the built-in default --------------------------------------------------------------------


def test_builtin_default_is_the_sample_vehicle():
    cfg = load_config()
    assert cfg.source == "<built-in default>"
    assert DEFAULT_CONFIG_PATH.name == "default.toml" and DEFAULT_CONFIG_PATH.is_file()
    assert cfg.filter.model == "kelly8"
    assert cfg.filter.predict_step_s == 0.1 and cfg.filter.output_rate_hz == 0.0
    initial = cfg.filter.initial
    assert initial.position_m == (0.0, 0.0, 0.0) and initial.sigma_position_m == (5.0, 5.0, 5.0)
    assert initial.speed_mps == 0.0 and initial.sigma_speed_mps == 0.5
    assert initial.attitude_deg == (0.0, 0.0, 0.0) and initial.sigma_attitude_deg == (3.0, 3.0, 5.0)
    assert initial.yaw_rate_degps == 0.0 and initial.sigma_yaw_rate_degps == 2.0
    noise = cfg.process_noise
    assert (noise.a_max_mps2, noise.a_weights) == (1.0, (0.1, 1.0, 0.3))
    assert (noise.omega_max_degps, noise.omega_weights, noise.tau_s) == (15.0, (0.07, 0.07, 0.25), 0.7)
    assert cfg.vehicle.wheelbase_m == 2.7
    assert list(cfg.sensors) == sorted(SENSOR_TYPES)
    assert all(sensor.type == name and sensor.enabled and sensor.gate and sensor.gate_probability == 0.997
               for name, sensor in cfg.sensors.items())
    params = {name: dict(sensor.params) for name, sensor in cfg.sensors.items()}
    assert params == {
        "ahrs": {"sigma_deg": 0.5, "yaw_sigma_factor": 3.0, "bias_deg": (0.0, 0.0, 0.0), "yaw_deviation_deg": ()},
        "compass": {"sigma_deg": 2.0, "convention": "yaw_rad", "declination_deg": 0.0, "bias_deg": 0.0,
                    "deviation_deg": ()},
        "doppler": {"sigma_min_mps": 0.05, "scale_factor": 0.02, "zupt_speed_mps": 0.2, "lateral_offset_m": 0.0,
                    "slant_deg": 30.0, "scale_error": 0.0},
        "encoder": {"sigma_min_mps": 0.02, "scale_factor": 0.01, "zupt_speed_mps": 0.1, "lateral_offset_m": 0.0,
                    "scale_error": 0.0},
        "gps": {"sigma_m": (1.5, 1.5, 3.0), "lever_arm_body_m": (0.0, 1.0, 1.5), "bias_m": (0.0, 0.0, 0.0),
                "coordinates": "nav", "utm_zone": 0, "hemisphere": "north", "sigma_per_hdop_m": 0.0, "max_hdop": 0.0, "min_satellites": 0, "accept_fix_types": ()},
        "gyro": {"sigma_degps": 0.3, "bias_degps": 0.0},
        "steering": {"sigma_deg": 0.5, "steering_ratio": 1.0, "min_speed_mps": 0.3, "bias_deg": 0.0,
                     "scale_error": 0.0, "cubic_per_rad2": 0.0},
        "survey": {"sigma_m": (0.05, 0.05, 0.05), "lever_arm_body_m": (0.0, 0.0, 0.0), "bias_m": (0.0, 0.0, 0.0)},
    }
    assert dict(cfg.inputs) == {}
    assert cfg.filter.zupt == ZuptConfig(enabled=True, dwell_s=1.0, sigma_speed_mps=0.01, sigma_yaw_rate_degps=0.05,
                                         max_silence_s=0.0)
    assert cfg.filter.failure == FailureConfig(
        enabled=True, max_consecutive_gated=5, min_gated_s=2.0, window_readings=50, max_gated_fraction=0.5,
        jump_nis=100.0, jump_gap_s=3.0, recovery="inflate", inflate_factor=10.0, probation_s=30.0, probation_passes=10)
    assert (cfg.filter.control_tau_s, cfg.filter.pitch_limit_deg) == (0.0, 89.0)


def test_missing_keys_take_the_schema_defaults(tmp_path):
    cfg = load_config(write(tmp_path, ENCODER))
    assert cfg.source == str(tmp_path / "c.toml")
    assert cfg.filter.initial.sigma_position_m == (10.0, 10.0, 10.0)
    assert cfg.filter.initial.sigma_attitude_deg == (5.0, 5.0, 10.0)
    assert cfg.filter.initial.sigma_yaw_rate_degps == 5.0
    assert cfg.sensors["enc"] == SensorConfig("enc", "encoder", True, True, 0.997, 0.0,
                                              {"sigma_min_mps": 0.02, "scale_factor": 0.01, "zupt_speed_mps": 0.1,
                                               "lateral_offset_m": 0.0, "scale_error": 0.0})
    empty = load_config(write(tmp_path, "", "empty.toml"))
    assert dict(empty.sensors) == {} and empty.to_dict()["sensors"] == {}


def test_ints_are_stored_as_floats(tmp_path):
    cfg = load_config(write(tmp_path, "[filter.initial]\nposition_m = [1, 2, 3]\n[vehicle]\nwheelbase_m = 3\n"))
    assert cfg.filter.initial.position_m == (1.0, 2.0, 3.0)
    assert all(type(v) is float for v in cfg.filter.initial.position_m)
    assert type(cfg.vehicle.wheelbase_m) is float


def test_config_objects_are_frozen():
    cfg = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.filter.predict_step_s = 1.0
    with pytest.raises(TypeError):
        cfg.sensors["gps"].params["sigma_m"] = (1.0, 1.0, 1.0)
    with pytest.raises(TypeError):
        cfg.sensors["x"] = cfg.sensors["gps"]


# --- schema consistency ----------------------------------------------------------------------


def test_every_sensor_type_has_a_parameter_table():
    assert set(schema.SENSOR_PARAM_KEYS) == set(SENSOR_TYPES)


def test_dataclass_fields_are_the_schema_keys():
    def names(keys):
        return [key.name for key in keys]

    def fields(cls):
        return [f.name for f in dataclasses.fields(cls)]

    assert fields(FilterConfig) == names(schema.FILTER.keys) + ["initial", "zupt", "failure"]
    assert fields(InitialConfig) == names(schema.FILTER_INITIAL.keys)
    assert fields(ZuptConfig) == names(schema.FILTER_ZUPT.keys)
    assert fields(FailureConfig) == names(schema.FILTER_FAILURE.keys)
    assert fields(ProcessNoiseConfig) == names(schema.PROCESS_NOISE.keys)
    assert fields(VehicleConfig) == names(schema.VEHICLE.keys)
    assert fields(NavFrameConfig) == names(schema.NAV_FRAME.keys)
    assert fields(SensorConfig) == ["name"] + names(schema.SENSOR_COMMON_KEYS) + ["params", "states"]
    assert fields(InputConfig) == ["name"] + names(schema.INPUT_KEYS)


def test_range_descriptions_and_bounds():
    step = schema.Range(0, 10, low_open=True)
    assert step.describe() == "in (0, 10]"
    assert not step.contains(0.0) and step.contains(1e-9) and step.contains(10.0) and not step.contains(10.5)
    assert schema.gt(0).describe() == "> 0" and schema.ge(1).describe() == ">= 1"
    assert schema.ge(1).contains(1.0) and not schema.gt(0).contains(0.0)


def test_toml_text_helpers():
    for module in (toml_text, config_package):
        tried = doctest.testmod(module)
        assert tried.failed == 0 and tried.attempted >= 2, module.__name__  # the examples are there and hold
    assert toml_text.toml_string('a"b\\c\n\x01\x7f') == '"a\\"b\\\\c\\n\\u0001\\u007F"'
    assert toml_text.toml_value([0.1, True, "x"]) == '[0.1, true, "x"]'


# --- reference and starter files -------------------------------------------------------------


def test_reference_file_is_the_generated_reference():
    assert REFERENCE_PATH.read_text(encoding="utf-8") == reference_toml()


def test_reference_loads_and_has_every_type_and_the_dr_mapping():
    cfg = load_config(REFERENCE_PATH)
    assert {name: sensor.type for name, sensor in cfg.sensors.items()} == {t: t for t in sorted(SENSOR_TYPES)}
    dr = cfg.inputs["dr"]
    assert (dr.match, dr.time_column, dr.time_scale, dr.time_offset_s) == ("dr*.csv", "time_ms", 0.001, 0.0)
    assert dict(dr.columns) == {"encoder.v": "speed", "steering.steer": "steer_deg"}
    assert dict(dr.scale) == {"steering.steer": 0.0174533}
    # every value in the reference is its schema default
    assert cfg.filter.initial.sigma_position_m == (10.0, 10.0, 10.0)
    assert cfg.sensors["doppler"].params["slant_deg"] == 0.0


def test_reference_documents_every_key():
    text = reference_toml()
    documented = [key for table in schema.FIXED_TABLES for key in table.keys]
    documented += [key for name in SENSOR_TYPES for key in schema.sensor_keys(name)]
    documented += list(schema.INPUT_KEYS)
    for key in documented:
        assert key.doc.split(";")[0][:40] in text.replace("\n# ", " "), key.name
    assert "# Unit: s. Must be in (0, 10]. Default: 0.1.\npredict_step_s = 0.1\n" in text
    assert "# Unit: m. 3 numbers, each > 0. Default: [1.5, 1.5, 3.0].\nsigma_m = [1.5, 1.5, 3.0]\n" in text


def test_starter_loads_and_equals_the_builtin_default(tmp_path):
    text = starter_toml()
    assert text.startswith("# kalnav configuration: the built-in sample vehicle")
    assert "\n# Unit: deg. Must be in [0, 85]. Default: 0.0.\nslant_deg = 30.0\n" in text
    cfg = load_config(write(tmp_path, text))
    assert cfg == load_config()
    assert cfg.to_dict() == load_config().to_dict()


# --- effective config: to_dict, to_toml, sha256 ----------------------------------------------


@pytest.mark.parametrize("path", [None, REFERENCE_PATH])
def test_to_toml_round_trips(tmp_path, path):
    cfg = load_config(path)
    again = load_config(write(tmp_path, cfg.to_toml()))
    assert again.to_dict() == cfg.to_dict()
    assert again == cfg
    assert again.to_toml() == cfg.to_toml()


def test_to_toml_is_deterministic_with_fixed_key_order(tmp_path):
    shuffled = ('[inputs.zz]\nscale = {"b.v" = 2}\ncolumns = {"b.v" = "vb", "a.v" = "va"}\n'
                'time_column = "t"\nmatch = "z*"\n'
                '[sensors.b]\nscale_factor = 0.02\ntype = "encoder"\n'
                '[sensors.a]\ntype = "encoder"\n[vehicle]\nwheelbase_m = 3.1\n')
    cfg = load_config(write(tmp_path, shuffled))
    # the same settings with every table and key in another order write the same text
    ordered = ('[vehicle]\nwheelbase_m = 3.1\n[sensors.a]\ntype = "encoder"\n'
               '[sensors.b]\ntype = "encoder"\nscale_factor = 0.02\n'
               '[inputs.zz]\nmatch = "z*"\ntime_column = "t"\ncolumns = {"a.v" = "va", "b.v" = "vb"}\n'
               'scale = {"b.v" = 2}\n')
    text = cfg.to_toml()
    assert text == load_config(write(tmp_path, ordered, "d.toml")).to_toml()
    assert text.index("[sensors.a]") < text.index("[sensors.b]") < text.index("[inputs.zz]")
    data = cfg.to_dict()
    assert list(data) == ["filter", "process_noise", "vehicle", "sensors", "inputs", "health", "nav_frame"]
    assert list(data["filter"]) == ["model", "predict_step_s", "output_rate_hz", "init", "control_tau_s",
                                    "pitch_limit_deg", "mode", "reference", "covariance_transition", "initial",
                                    "zupt", "failure"]
    assert list(data["sensors"]) == ["a", "b"]
    assert list(data["sensors"]["b"]) == ["type", "enabled", "gate", "gate_probability", "time_offset_s",
                                         "sigma_min_mps", "scale_factor", "zupt_speed_mps", "lateral_offset_m",
                                         "scale_error"]
    assert list(data["inputs"]["zz"]) == ["match", "time_column", "time_scale", "time_offset_s",
                                         "columns", "scale", "unusable_rows"]
    assert list(data["inputs"]["zz"]["columns"]) == ["a.v", "b.v"]
    assert list(cfg.sensors) == ["a", "b"]
    text = cfg.to_toml()
    assert text.index("[sensors.a]") < text.index("[sensors.b]") < text.index("[inputs.zz]")
    assert '[inputs.zz.columns]\n"a.v" = "va"\n"b.v" = "vb"\n' in text
    assert '[inputs.zz.scale]\n"b.v" = 2.0\n' in text


def test_sha256_is_of_to_toml_and_ignores_source(tmp_path):
    cfg = load_config()
    assert cfg.sha256 == hashlib.sha256(cfg.to_toml().encode("utf-8")).hexdigest()
    copy = load_config(write(tmp_path, cfg.to_toml()))
    assert copy.source != cfg.source and copy.sha256 == cfg.sha256
    changed = load_config(None, ["vehicle.wheelbase_m=2.8"])
    assert changed.sha256 != cfg.sha256


# --- overrides -------------------------------------------------------------------------------


def test_overrides_parse_toml_values_and_bare_strings(tmp_path):
    cfg = load_config(None, [
        "filter.predict_step_s=0.05",
        "filter.initial.position_m=[1, 2, 3]",
        "sensors.gps.enabled=false",
        "sensors.g2.type=gps",
        "sensors.g2.sigma_m=[2, 2, 4]",
        'inputs.dr.columns."encoder.v"=speed',
        "inputs.dr.match=dr*.csv",
        "inputs.dr.time_column = time_ms",
        'sensors.compass.convention="heading_deg"',
    ])
    assert cfg.source == "<built-in default>"
    assert cfg.filter.predict_step_s == 0.05
    assert cfg.filter.initial.position_m == (1.0, 2.0, 3.0)
    assert cfg.sensors["gps"].enabled is False
    assert cfg.sensors["g2"].params == {"sigma_m": (2.0, 2.0, 4.0), "lever_arm_body_m": (0.0, 0.0, 0.0),
                                        "bias_m": (0.0, 0.0, 0.0), "coordinates": "nav", "utm_zone": 0,
                                        "hemisphere": "north", "sigma_per_hdop_m": 0.0, "max_hdop": 0.0, "min_satellites": 0, "accept_fix_types": ()}
    assert list(cfg.sensors) == sorted(cfg.sensors)
    assert cfg.inputs["dr"].columns == {"encoder.v": "speed"}
    assert (cfg.inputs["dr"].match, cfg.inputs["dr"].time_column) == ("dr*.csv", "time_ms")
    assert cfg.sensors["compass"].params["convention"] == "heading_deg"
    file_cfg = load_config(write(tmp_path, ENCODER), ["sensors.enc.scale_factor=0.03"])
    assert file_cfg.source == str(tmp_path / "c.toml")
    assert file_cfg.sensors["enc"].params["scale_factor"] == 0.03


def test_a_key_set_twice_is_an_error_naming_both():
    assert config_error(None, ["vehicle.wheelbase_m=2", "sensors.gps.gate=false", "vehicle.wheelbase_m = 3"]) == (
        "--set: vehicle.wheelbase_m: given twice ('vehicle.wheelbase_m=2' and 'vehicle.wheelbase_m = 3'); "
        "give each key once")
    # the same key spelled with quotes is the same key
    assert "given twice" in config_error(None, ["vehicle.wheelbase_m=2", '"vehicle".wheelbase_m=3'])


def test_a_table_and_a_key_inside_it_may_both_be_set():
    cfg = load_config(None, ["sensors.g2={type = \"gps\"}", "sensors.g2.sigma_m=[2, 2, 4]"])
    assert cfg.sensors["g2"].params["sigma_m"] == (2.0, 2.0, 4.0)
    assert cfg.overrides == ((("sensors", "g2"), 'sensors.g2={type = "gps"}'),
                             (("sensors", "g2", "sigma_m"), "sensors.g2.sigma_m=[2, 2, 4]"))


def test_source_of_names_set_for_overridden_keys_their_tables_and_keys_inside():
    cfg = load_config(None, ["process_noise.tau_s=0.5", "sensors.gps={type = \"gps\"}"])
    assert cfg.source_of(("process_noise", "tau_s")) == "--set"
    assert cfg.source_of(("process_noise",)) == "--set"
    assert cfg.source_of(("sensors", "gps", "sigma_m")) == "--set"
    assert cfg.source_of(("process_noise", "a_max_mps2"), ("vehicle",)) == "<built-in default>"
    assert load_config(None).source_of(("process_noise", "tau_s")) == "<built-in default>"


@pytest.mark.parametrize("override, message", [
    ("filter.predict_step_s=abc", "--set: filter.predict_step_s: expected a number, got string 'abc'"),
    ("filter.predict_step_s", "--set: 'filter.predict_step_s': expected key.path=value"),
    ("process_noise.tau_s=0", "--set: process_noise.tau_s: must be > 0, got 0"),
    ("sensors.gps.sigma_m=[1, 2]", "--set: sensors.gps.sigma_m: expected 3 numbers, got 2"),
    ("sensors.g2.sigma_m=[1, 2, 3]", "--set: sensors.g2.type: missing required key"),
    ("filter.model.name=x", "--set: filter.model: cannot set filter.model.name inside string 'kelly8'"),
    ("a b=1", "--set: 'a b': not a TOML key path"),
    ("filter.typo=1", ("--set: filter.typo: unknown key (known in filter: control_tau_s, covariance_transition, "
                       "failure, init, initial, mode, model, output_rate_hz, pitch_limit_deg, predict_step_s, "
                       "reference, zupt)")),
    ("filter.failure.window_readings=2.5",
     "--set: filter.failure.window_readings: expected an integer, got number 2.5"),
    ("filter.failure.max_consecutive_gated=-1", "--set: filter.failure.max_consecutive_gated: must be >= 0, got -1"),
    ('filter.failure.recovery="reset"',
     "--set: filter.failure.recovery: unknown recovery 'reset' (known: inflate, reinitialise)"),
    ("filter.pitch_limit_deg=90", "--set: filter.pitch_limit_deg: must be in (0, 90), got 90"),
    ("sensors.encoder.zupt_speed_mps=0", "--set: sensors.encoder.zupt_speed_mps: must be > 0, got 0"),
])
def test_bad_overrides_name_set_and_the_key(override, message):
    assert message in config_error(None, [override])


def test_file_errors_name_the_file_even_with_overrides(tmp_path):
    path = write(tmp_path, "[vehicle]\nwheelbase_m = 0\n")
    assert config_error(path, ["vehicle.wheelbase_m=2.7"]) == (
        f"{path}: vehicle.wheelbase_m: must be > 0, got 0")


# --- bad configs -----------------------------------------------------------------------------

BAD_CONFIGS = [
    ('[sensors.gps]\ntype = "gps"\nsigma_m = [1.5, 3.0]\n',
     "sensors.gps.sigma_m: expected 3 numbers, got 2"),
    ('[sensors.gps]\ntype = "gps"\nsigma = 1.0\n',
     "sensors.gps.sigma: unknown key (known for gps: accept_fix_types, bias_m, coordinates, enabled, gate, "
     "gate_probability, hemisphere, lever_arm_body_m, max_hdop, min_satellites, sigma_m, sigma_per_hdop_m, states, "
     "time_offset_s, type, utm_zone)"),
    ('[sensors.compass]\ntype = "compass"\ndeviation_deg = [1.0, 2.0, 3.0]\n',
     "sensors.compass.deviation_deg: expected 0, 2 or 4 numbers (a1, b1, a2, b2), got 3"),
    ('[filter]\npredict_step_s = "fast"\n', "filter.predict_step_s: expected a number, got string 'fast'"),
    ("[process_noise]\ntau_s = -1\n", "process_noise.tau_s: must be > 0, got -1"),
    ('[sensors.enc]\ntype = "odometer"\n',
     "sensors.enc.type: unknown sensor type 'odometer' (known: ahrs, compass, doppler, encoder, gps, "
     "gyro, steering, survey)"),
    ("[sensors.enc]\nsigma_min_mps = 0.1\n", "sensors.enc.type: missing required key"),
    (ENCODER + DR_INPUT + 'columns = {"enc.q" = "speed"}\n',
     "inputs.dr.columns.\"enc.q\": field 'q' is not a field of encoder (fields: v)"),
    ('[sensors.wheel]\ntype = "encoder"\n' + DR_INPUT + 'columns = {"enc.v" = "speed"}\n',
     "inputs.dr.columns.\"enc.v\": unknown sensor 'enc' (configured: wheel)"),
    ("[filter.initial]\nsigma_position_m = [1, 2, 3, 4]\n",
     "filter.initial.sigma_position_m: expected 3 numbers, got 4"),
    ("[filter.initial]\nsigma_attitude_deg = [1, -2, 3]\n",
     "filter.initial.sigma_attitude_deg[1]: must be >= 0, got -2"),
    ('[filter.initial]\nposition_m = [0, "north", 0]\n',
     "filter.initial.position_m[1]: expected a number, got string 'north'"),
    ("[vehicle]\nwheelbase_m = true\n", "vehicle.wheelbase_m: expected a number, got boolean true"),
    ("[filter]\npredict_step_s = 10.5\n", "filter.predict_step_s: must be in (0, 10], got 10.5"),
    ("[filter]\noutput_rate_hz = nan\n", "filter.output_rate_hz: must be a finite number, got nan"),
    ('[filter]\nmodel = "kelly12"\n', "filter.model: unknown filter model 'kelly12' (known: kelly8)"),
    ("[gnss]\nrate = 1\n", "gnss: unknown table (known: filter, health, inputs, nav_frame, process_noise, sensors, vehicle)"),
    ("[filter.initial]\nspeed = 1\n", "filter.initial.speed: unknown key (known in filter.initial: "),
    ("[filter]\ninitial = 3\n", "filter.initial: expected a table, got number 3"),
    ("sensors = [1, 2]\n", "sensors: expected a table, got array of 2"),
    ('[sensors."front gps"]\ntype = "gps"\n', "sensors.\"front gps\": invalid name"),
    ('[sensors.enc]\ntype = "encoder"\ngate = 1\n', "sensors.enc.gate: expected true or false, got number 1"),
    ('[sensors.enc]\ntype = "encoder"\ngate_probability = 1.0\n',
     "sensors.enc.gate_probability: must be in (0, 1), got 1.0"),
    ('[sensors.enc]\ntype = "encoder"\nslant_deg = 10\n', "sensors.enc.slant_deg: unknown key (known for encoder: "),
    ('[sensors.dop]\ntype = "doppler"\nslant_deg = 90\n', "sensors.dop.slant_deg: must be in [0, 85], got 90"),
    ('[sensors.c]\ntype = "compass"\nconvention = "heading_rad"\n',
     "sensors.c.convention: unknown compass convention 'heading_rad' (known: yaw_rad, heading_deg)"),
    ('[sensors.c]\ntype = "compass"\ndeclination_deg = 181\n',
     "sensors.c.declination_deg: must be in [-180, 180], got 181"),
    ('[sensors.a]\ntype = "ahrs"\nyaw_sigma_factor = 0.5\n', "sensors.a.yaw_sigma_factor: must be >= 1, got 0.5"),
    ('[sensors.s]\ntype = "steering"\nsteering_ratio = 0\n', "sensors.s.steering_ratio: must be > 0, got 0"),
    ('[sensors.s]\ntype = 3\n', "sensors.s.type: expected a string, got number 3"),
    (ENCODER + '[inputs.dr]\ntime_column = "t"\ncolumns = {"enc.v" = "speed"}\n',
     "inputs.dr.match: missing required key"),
    (ENCODER + DR_INPUT, "inputs.dr.columns: missing required key"),
    (ENCODER + DR_INPUT + "columns = {}\n", "inputs.dr.columns: must map at least one \"sensor.field\""),
    (ENCODER + DR_INPUT + '[inputs.dr.columns]\nenc.v = "speed"\n',
     'inputs.dr.columns.enc: expected a quoted key "sensor.field"'),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = 3}\n', "inputs.dr.columns.\"enc.v\": expected a string, got number 3"),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = "t"}\n', "inputs.dr.columns.\"enc.v\": column 't' is the time column"),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = "speed"}\nscale = {"enc.w" = 2}\n',
     "inputs.dr.scale.\"enc.w\": not a key of inputs.dr.columns"),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = "speed"}\nscale = {"enc.v" = 0}\n',
     "inputs.dr.scale.\"enc.v\": must not be 0"),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = "speed"}\ntime_scale = 0\n', "inputs.dr.time_scale: must be > 0, got 0"),
    (ENCODER + '[inputs.dr]\nmatch = ""\ntime_column = "t"\ncolumns = {"enc.v" = "speed"}\n',
     "inputs.dr.match: must not be empty"),
    (ENCODER + DR_INPUT + 'columns = {"enc.v" = "speed"}\nunit = "ms"\n',
     "inputs.dr.unit: unknown key (known in inputs.dr: columns, match, scale, time_column, "),
]


@pytest.mark.parametrize("text, message", BAD_CONFIGS, ids=[m.split(":")[0] for _, m in BAD_CONFIGS])
def test_bad_config_names_file_and_key_path(tmp_path, text, message):
    path = write(tmp_path, text)
    error = config_error(path)
    assert error.startswith(f"{path}: ")
    assert message in error


def test_unreadable_and_invalid_files(tmp_path):
    missing = tmp_path / "missing.toml"
    assert config_error(missing) == f"{missing}: cannot read: No such file or directory"
    assert config_error(tmp_path) == f"{tmp_path}: cannot read: Is a directory"
    error = config_error(write(tmp_path, "[filter\n"))
    assert error.startswith(f"{tmp_path / 'c.toml'}: invalid TOML: ") and "line 1" in error
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"x = 1\n\xff")
    assert config_error(binary) == f"{binary}: invalid TOML: not UTF-8 text (byte 6)"


def test_the_example_configs_load_with_their_mappings_and_geometry():
    """configs/examples/*.toml load without the recorded logs they map (the validation tests,
    which replay them, skip when ../shared/datasets is absent; these do not)."""
    examples = Path(__file__).resolve().parents[1] / "configs" / "examples"
    assert sorted(path.name for path in examples.glob("*.toml")) == ["comma2k19.toml", "kitti.toml",
                                                                     "victoria_park.toml"]
    vp = load_config(examples / "victoria_park.toml")
    assert vp.vehicle.wheelbase_m == 2.83
    assert sorted(vp.sensors) == ["encoder", "gps", "steering"]
    assert vp.inputs["gps"].columns == {"gps.x": "x_east_m", "gps.y": "y_north_m"}  # horizontal only
    assert vp.inputs["dr"].time_scale == 0.001
    kitti = load_config(examples / "kitti.toml")
    assert kitti.inputs["oxts"].columns["encoder.v"] == "vf_mps"
    assert kitti.sensors["gps"].params["coordinates"] == "geodetic"
    comma = load_config(examples / "comma2k19.toml")
    assert sorted(comma.sensors) == ["encoder", "gps", "gyro"] and sorted(comma.inputs) == ["can", "imu", "ublox"]
