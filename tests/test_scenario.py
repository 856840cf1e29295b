import pytest
from typer.testing import CliRunner

from ast_toolkit.cli import app
from ast_toolkit.scenario import (
    DEFAULT_DESCRIPTION,
    DEFAULT_NAME,
    DEFAULT_SCENARIO_PATH,
    Scenario,
    ScenarioError,
    default_scenario_toml,
    load_scenario,
    scenario_from_dict,
)

from .conftest import DEFAULT_SCENARIO, ROOT


def test_default_file_holds_the_built_in_defaults(scenario):
    assert scenario.name == "a320_landing"
    assert scenario.model_dump(exclude={"name", "description"}) == Scenario().model_dump(
        exclude={"name", "description"}
    )


def test_every_key_of_every_section_is_written_in_the_default_file():
    text = DEFAULT_SCENARIO.read_text()
    for section, value in Scenario().model_dump().items():
        if isinstance(value, dict):
            for key, sub in value.items():
                if key == "params":  # the attacker's own keys: a table of its own
                    assert f"\n[{section}.{key}]" in text
                elif isinstance(sub, dict):
                    for leaf in type(getattr(getattr(Scenario(), section), key)).model_fields:
                        if key == "lane":
                            assert f"\n{leaf} =" in text, f"[{section}.{key}] {leaf} missing"
                elif sub is None:  # optional: shown commented out
                    assert f"\n# {key} =" in text, f"[{section}] {key} missing"
                else:
                    assert f"\n{key} =" in text, f"[{section}] {key} missing"


@pytest.mark.parametrize(
    ("data", "first_line"),
    [
        ({"fcc": {"lane": {"kpp": 1.0}}}, "key 'fcc.lane.kpp': unknown key"),
        ({"monitor": {"threshold_deg": -1.0}},
         "key 'monitor.threshold_deg': value -1.0: must be a number > 0.0 and <= 30.0"),
        # Both bounds of a range, though the field declares them as ge and le.
        ({"aircraft": {"h_agl_ft": 100}}, "key 'aircraft.h_agl_ft': value 100: must be a number between 200.0 and 3000.0"),
        ({"campaign": {"sim_seconds": -1.0}}, "key 'campaign.sim_seconds': value -1.0: must be a number >= 0.0"),
        ({"aircraft": {"model": "B747"}}, "key 'aircraft.model': value 'B747': must be \"A320\""),
        ({"fcc": {"mon": {"ki": "fast"}}}, "key 'fcc.mon.ki': value 'fast': must be a number between 0.0 and 10.0"),
        ({"monitor": {"on_trip": "explode"}}, "key 'monitor.on_trip': value 'explode': must be \"stop\" or \"continue\""),
        ({"aircraft": 5}, "key 'aircraft': value 5: must be a table"),
        # Strict types: no number from a boolean or a string, no boolean from a number, no int from a float.
        ({"monitor": {"threshold_deg": True}}, "key 'monitor.threshold_deg': value True: must be a number"),
        ({"aircraft": {"h_agl_ft": "1000"}}, "key 'aircraft.h_agl_ft': value '1000': must be a number"),
        ({"campaign": {"trace_records_only": 1}}, "key 'campaign.trace_records_only': value 1: must be true or false"),
        ({"monitor": {"confirm_frames": 5.0}}, "key 'monitor.confirm_frames': value 5.0: must be an integer between 1 and 1000"),
        # Finite numbers only, in the sections and in [campaign.params].
        ({"campaign": {"sim_seconds": float("inf")}}, "key 'campaign.sim_seconds': value inf: must be a finite number >= 0.0"),
        ({"oracles": {"nz_max_g": float("nan")}}, "key 'oracles.nz_max_g': value nan: must be a finite number"),
        ({"campaign": {"params": {"sigma": float("inf")}}}, "key 'campaign.params.sigma': value inf: must be a finite number"),
        ({"campaign": {"params": {"a": [1.0, {"b": float("-inf")}]}}},
         "key 'campaign.params.a.1.b': value -inf: must be a finite number"),
        # No control characters in strings (a newline is allowed in the free-text description only).
        ({"description": "a\x00b"}, "key 'description': value 'a\\x00b': must not hold control characters (found U+0000)"),
        ({"campaign": {"params": {"s": "x\x1b[31m"}}}, "key 'campaign.params.s'"),
        # Cross-key rules name both keys in full.
        ({"fcc": {"mon": {"flare_ra_ft": 150.0}}},
         "keys 'fcc.mon.flare_ra_ft' (150.0) and 'fcc.mon.flare_exit_ra_ft' (100.0): "
         "fcc.mon.flare_exit_ra_ft must be >= fcc.mon.flare_ra_ft"),
        ({"fcc": {"lane": {"flare_ra_ft": 150.0}}}, "keys 'fcc.lane.flare_ra_ft' (150.0) and 'fcc.lane.flare_exit_ra_ft'"),
        ({"fcc": {"max_delay_s": 0.02}}, "keys 'fcc.max_delay_s' (0.02) and 'fcc.frame_s' (0.01): "
         "fcc.max_delay_s must be <= fcc.frame_s"),
        ({"aircraft": {"integration_hz": 333}}, "keys 'aircraft.integration_hz' (333) and 'fcc.frame_s' (0.01): "
         "aircraft.integration_hz times fcc.frame_s must be a whole number"),
        ({"campaign": {"address": "head:99999"}}, "key 'campaign.address': value 'head:99999': the port must be between 1 and 65535"),
        ({"campaign": {"address": "head node"}}, "key 'campaign.address': value 'head node': must be HOST:PORT"),
    ],
)
def test_bad_values_name_the_file_key_value_and_what_is_allowed_on_the_first_line(data, first_line):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "my.toml")
    first = str(err.value).splitlines()[0]
    assert first.startswith(f"my.toml: {first_line}"), first
    assert "pydantic" not in str(err.value)


def test_ints_are_numbers_and_a_newline_is_free_text():
    sc = scenario_from_dict({"aircraft": {"h_agl_ft": 1500, "vc_kts": 140}, "description": "two\nlines\tand a tab"})
    assert sc.aircraft.h_agl_ft == 1500.0 and isinstance(sc.aircraft.h_agl_ft, float)
    assert sc.description == "two\nlines\tand a tab"


def test_several_errors_one_a_line():
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"campaign": {"workers": 100_000, "backend": "nope"}, "monitor": {"kpp": 1}}, "my.toml")
    lines = str(err.value).splitlines()
    assert lines == [
        "my.toml: key 'monitor.kpp': unknown key (check the spelling; `ast-toolkit scenario init FILE` writes every key)",
        "my.toml: key 'campaign.workers': value 100000: must be an integer between 0 and 512",
        "my.toml: key 'campaign.backend': value 'nope': must be \"process\", \"serial\" or \"ray\"",
    ]
    assert [p.key for p in err.value.problems] == ["monitor.kpp", "campaign.workers", "campaign.backend"]


@pytest.mark.parametrize("name", ["../../x", "/tmp/evil", "a/b", ".hidden", "", "x\x00y", "a b"])
def test_a_name_is_a_slug_never_a_path(name):
    with pytest.raises(ScenarioError, match="key 'name'"):
        scenario_from_dict({"name": name}, "my.toml")


def test_the_committed_scenarios_load():
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        assert load_scenario(path).name == path.stem


@pytest.mark.parametrize(
    "text",
    [
        "x = " + "[" * 10_000 + "]" * 10_000,
        "x = " + "{a = " * 10_000 + "1" + "}" * 10_000,
        "[campaign.params." + ".".join(["a"] * 10_000) + "]\n",
        "[campaign.params]\nx = " + "[" * 200 + "]" * 200,
    ],
    ids=["arrays", "inline-tables", "table-header", "params-arrays"],
)
def test_deep_nesting_is_a_scenario_error_not_a_recursion_error(tmp_path, text):
    path = tmp_path / "deep.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: ")
    assert len(str(err.value).splitlines()) == 1


def test_the_documented_default_is_generated_from_the_models():
    text = default_scenario_toml()
    assert DEFAULT_SCENARIO.read_text() == text, "regenerate: ast-toolkit scenario init --force " \
        "scenarios/a320_landing.toml ast_toolkit/data/a320_landing.toml"
    assert DEFAULT_SCENARIO_PATH.read_text() == text
    # It loads to the model defaults (the same Scenario as the hand-written file it replaced).
    assert load_scenario(DEFAULT_SCENARIO_PATH).model_dump() == Scenario(
        name=DEFAULT_NAME, description=DEFAULT_DESCRIPTION).model_dump()
    # Each key's comment holds its description and both bounds, from the field.
    assert "# Start height above ground, ft. Allowed: 200.0 to 3000.0.\nh_agl_ft = 1000.0\n" in text
    assert "# Discrepancy threshold on d, deg. Allowed: > 0.0 and <= 30.0.\nthreshold_deg = 4.0\n" in text
    assert "# Budget in simulated seconds; 0 = no limit. Allowed: >= 0.0." in text
    assert '# policy = "mlp"\n' in text and "[campaign.params]\n# arms = [\n#     { agent = \"cmaes\", policy = \"fourier\", share = 1.0, flat = \"sobol\" },\n" in text
    field = Scenario.model_fields["aircraft"].annotation.model_fields["h_agl_ft"]
    assert field.description == "Start height above ground, ft."


def test_scenario_init_writes_the_default_and_refuses_to_overwrite(tmp_path):
    runner = CliRunner()
    path = tmp_path / "mine.toml"
    result = runner.invoke(app, ["scenario", "init", str(path)])
    assert result.exit_code == 0, result.output
    assert path.read_text() == default_scenario_toml()
    path.write_text("name = 'edited'\n")
    result = runner.invoke(app, ["scenario", "init", str(path)])
    assert result.exit_code == 2
    assert result.stderr.splitlines()[0] == f"error: {path}: exists already; --force overwrites it"
    assert path.read_text() == "name = 'edited'\n"
    result = runner.invoke(app, ["scenario", "init", "--force", str(path)])
    assert result.exit_code == 0 and path.read_text() == default_scenario_toml()


def test_scenario_check_validates_without_flying(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["scenario", "check", str(DEFAULT_SCENARIO)])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip().splitlines() == [f"{DEFAULT_SCENARIO}: OK (scenario 'a320_landing': every key known, typed and in range)"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[monitor]\nconfirm_frames = 0\nthreshold_deg = true\n")
    result = runner.invoke(app, ["scenario", "check", str(bad)])
    assert result.exit_code == 2
    assert result.stderr.splitlines() == [
        f"error: {bad}: key 'monitor.threshold_deg': value True: must be a number > 0.0 and <= 30.0",
        f"{bad}: key 'monitor.confirm_frames': value 0: must be an integer between 1 and 1000",
    ]


def test_per_lane_overrides_make_dissimilar_lanes():
    sc = scenario_from_dict({"fcc": {"lane": {"kp": 1.0}, "mon": {"kp": 1.7, "ground_debounce_frames": 12}}})
    assert sc.fcc.lane_params("com").kp == 1.0
    assert sc.fcc.lane_params("mon").kp == 1.7
    assert sc.fcc.lane_params("mon").ground_debounce_frames == 12
    assert sc.fcc.lane_params("com").ground_debounce_frames == Scenario().fcc.lane.ground_debounce_frames


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[fcc\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: not valid TOML.*line 1"):
        load_scenario(bad)


def test_cli_reports_a_bad_scenario_with_exit_code_2_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[monitor]\nconfirm_frames = 0\n")
    result = CliRunner().invoke(app, ["simulate", str(bad)])
    assert result.exit_code == 2
    assert result.stderr.splitlines() == [
        f"error: {bad}: key 'monitor.confirm_frames': value 0: must be an integer between 1 and 1000"]
    assert "Traceback" not in result.output


def test_the_resolved_scenario_round_trips_through_toml(tmp_path):
    sc = load_scenario(DEFAULT_SCENARIO).with_updates(
        {"fcc.mon.kp": 1.7, "campaign.params": {"sigma": 0.3}, "campaign.policy": "fourier"}
    )
    path = tmp_path / "resolved.toml"
    path.write_text(sc.to_toml())
    back = load_scenario(path)
    assert back == sc
    assert back.fcc.lane_params("mon").kp == 1.7
    assert back.sim_key() == sc.sim_key()
    # The campaign does not change what is flown; a lane gain does.
    assert sc.with_updates({"campaign.seed": 9}).sim_key() == sc.sim_key()
    assert sc.with_updates({"fcc.lane.kp": 1.4}).sim_key() != sc.sim_key()
