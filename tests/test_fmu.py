"""The FMU lane (ast_toolkit.lanes.fmu) against the real example FMUs (examples/fmu_pitch_law), built
once per session: the C pitch law equals the Python one bit for bit, through FMI 2.0 and FMI 3.0;
reset, snapshot/restore and force_mode behave as the Python lanes do; each bad FMU is one line."""

from __future__ import annotations

import math
import struct
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ast_toolkit.contract import Mode
from ast_toolkit.lanelaw import LaneFault, LaneLaw, LawError, capabilities
from ast_toolkit.lanes.fmu import TOOLKIT_SIGNALS, FmuError, FmuLane, FmuLaw
from ast_toolkit.lanes.pitch import Lane
from ast_toolkit.scenario import LaneParams

from .fmu_build import build_fmus, edit_fmu, sub_once

FRAME_S = 0.01
FAULT_FRAME = 300
VARIANTS = ("fmi2", "fmi3", "stale_q", "debounce_gt", "mode_prev_strut", f"fault_after_{FAULT_FRAME}",
            f"fmi3_fault_after_{FAULT_FRAME}")
#: Every parameter away from its default (the flare and ground thresholds, the limits, the gains).
OTHER_PARAMS = dict(kff=1.1, kp=2.2, ki=0.9, ki_flare=0.7, integrator_min_deg=-20.0, integrator_max_deg=22.0,
                    order_min_deg=-18.0, order_max_deg=17.5, rate_limit_dps=300.0, flare_ra_ft=40.0,
                    flare_exit_ra_ft=90.0, flare_bias_deg=3.0, flare_bias_ramp_s=2.0, wow_compression_ft=0.02,
                    ground_debounce_frames=12, air_debounce_frames=5, ground_washout_s=0.5)
TRIM_DEG = -3.5


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    return build_fmus(tmp_path_factory.mktemp("fmus"), VARIANTS)


def _law(path: Path, **kw) -> FmuLaw:
    return FmuLaw.from_bytes(path.read_bytes(), path.name, frame_s=FRAME_S, **kw)


# -- the sample streams --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Stream:
    """A lane's samples, frame by frame (lists of Python floats)."""

    u_dps: list[float]
    q_dps: list[float]
    ra_ft: list[float]
    strut_ft: list[float]

    def __len__(self) -> int:
        return len(self.u_dps)

    def frame(self, k: int) -> tuple[float, float, float, float]:
        return self.u_dps[k], self.q_dps[k], self.ra_ft[k], self.strut_ft[k]


def _stream(seed: int) -> Stream:
    """An approach that flares, climbs back out of the flare, lands with bounces (contacts shorter and
    longer than the debounces, air gaps shorter and longer) and rolls out; the set-point jumps between
    large values (saturation, rate limit) and the pitch rate follows it with noise."""
    rng = np.random.default_rng(seed)
    ra = np.concatenate([np.linspace(300.0, 35.0, 1500), np.linspace(35.0, 130.0, 400),
                         np.linspace(130.0, 0.0, 1300), np.zeros(2800)])
    ra = np.maximum(ra + rng.normal(0.0, 0.5, ra.size), 0.0)
    n = ra.size
    strut = np.zeros(n)
    k = 3200
    for contact, gap in ((8, 30), (30, 3), (8, 4), (70, 3), (40, 12), (60, 25), (15, 60), (400, 6), (200, 1)):
        strut[k: k + contact] = rng.uniform(0.021, 0.4, contact)  # above both lanes' weight-on-wheels
        k += contact + gap
    strut[k:] = rng.uniform(0.021, 0.3, n - k)
    strut[k + 100] = 0.015  # one frame between the two thresholds
    u = np.zeros(n)
    k = 0
    while k < n:
        length = int(rng.integers(1, 120))
        u[k: k + length] = rng.choice([rng.normal(0.0, 2.0), rng.uniform(-30.0, 30.0)], p=[0.7, 0.3])
        k += length
    q = np.zeros(n)
    for i in range(1, n):
        q[i] = q[i - 1] + 0.05 * (u[i] - q[i - 1]) + rng.normal(0.0, 0.3)
    return Stream(u.tolist(), q.tolist(), ra.tolist(), strut.tolist())


@pytest.fixture(scope="module")
def stream() -> Stream:
    return _stream(7)


@dataclass
class Run:
    """What a lane gave frame by frame."""

    order: list[float]
    integrator: list[float]
    mode: list[int]
    bias: list[float]
    flare_time: list[float]
    wow: list[int]
    air: list[int]


def _run_python(lane: Lane, stream: Stream, frames: range | None = None) -> Run:
    run = Run([], [], [], [], [], [], [])
    for k in frames if frames is not None else range(len(stream)):
        run.order.append(lane.step(*stream.frame(k)))
        run.integrator.append(lane.integrator_deg)
        run.mode.append(int(lane.mode))
        run.bias.append(lane.bias_deg)
        run.flare_time.append(lane.flare_time_s)
        run.wow.append(lane.wow_frames)
        run.air.append(lane.air_frames)
    return run


def _run_fmu(lane: FmuLane, stream: Stream, frames: range | None = None, forced: list | None = None) -> Run:
    run = Run([], [], [], [], [], [], [])
    previous = None
    for k in frames if frames is not None else range(len(stream)):
        if forced is not None and (k == 0 or forced[k] != previous):
            lane.force_mode(forced[k])
            previous = forced[k]
        run.order.append(lane.step(*stream.frame(k)))
        seen = lane.observe()
        run.integrator.append(seen["integrator_deg"])
        run.mode.append(seen["mode"])
        run.bias.append(seen["bias_deg"])
        run.flare_time.append(seen["flare_time_s"])
        run.wow.append(seen["wow_frames"])
        run.air.append(seen["air_frames"])
    return run


def _first_difference(a: Run, b: Run, fields: tuple[str, ...] = ("order", "integrator", "mode", "bias",
                                                                  "flare_time", "wow", "air")) -> str | None:
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        assert len(x) == len(y)
        for k, (p, q) in enumerate(zip(x, y, strict=True)):
            same = _bits(p) == _bits(q) if isinstance(p, float) and isinstance(q, float) else p == q
            if not same:
                return f"{name} differs first at frame {k}: {p!r} vs {q!r}"
    return None


def _bits(x: float) -> bytes:
    """The IEEE double's bytes: equal floats with other bits (0.0 and -0.0, two NaNs) differ."""
    return struct.pack("<d", x)


def _coverage(run: Run, params: LaneParams) -> dict[str, int]:
    """How often the stream drove the Python law through each of its branches."""
    modes = np.asarray(run.mode)
    order = np.asarray(run.order)
    steps = np.abs(np.diff(order))
    changes = {(int(a), int(b)) for a, b in zip(modes[:-1], modes[1:], strict=True) if a != b}
    return {
        "frames_" + Mode(m).name: int((modes == m).sum()) for m in Mode
    } | {
        "flight_to_flare": int((Mode.FLIGHT, Mode.FLARE) in changes),
        "flare_to_flight": int((Mode.FLARE, Mode.FLIGHT) in changes),
        "flare_to_ground": int((Mode.FLARE, Mode.GROUND) in changes),
        "ground_to_flare": int((Mode.GROUND, Mode.FLARE) in changes),
        "at_order_min": int((order == params.order_min_deg).sum()),
        "at_order_max": int((order == params.order_max_deg).sum()),
        "rate_limited": int(np.isclose(steps, params.rate_limit_dps * FRAME_S, rtol=1e-12, atol=0).sum()),
    }


# -- the build ---------------------------------------------------------------------------------------


def test_every_variant_is_a_source_fmu_with_its_own_identity(fmus):
    laws = {name: _law(path) for name, path in fmus.items()}
    assert len({law.identity.guid for law in laws.values()}) == len(laws)
    assert len({law.identity.sha256 for law in laws.values()}) == len(laws)
    assert laws["fmi2"].identity.version == "2.0" and laws["fmi3"].identity.version == "3.0"
    assert laws["stale_q"].identity.name == "pitch_law_stale_q"
    for name, path in fmus.items():
        members = set(zipfile.ZipFile(path).namelist())
        fmi3 = name.startswith("fmi3")
        assert f"binaries/{'x86_64-linux' if fmi3 else 'linux64'}/{path.stem}.so" in members
        assert {"sources/pitch_law.c", "sources/pitch_model.c", "sources/pitch_config.h"} <= members
        assert ("sources/buildDescription.xml" in members) == fmi3


def test_the_law_is_described_with_laneparams_names_and_defaults(fmus):
    law = _law(fmus["fmi2"])
    assert law.parameters == LaneParams().model_dump()
    assert law.signals == ("mode", "integrator_deg", "bias_deg", "flare_time_s", "wow_frames", "air_frames")
    assert law.capabilities == {"snapshot": True, "force_mode": True}
    assert law.identity.kind == "fmu" and law.identity.source == "pitch_law.fmu"


def test_a_generic_fmi_master_flies_the_fmus_as_the_python_law(fmus):
    fmpy = pytest.importorskip("fmpy")
    inputs = np.array([(0.0, 4.0, 0.5, 80.0, 0.0, -1), (1.0, 4.0, 0.5, 80.0, 0.0, -1)], dtype=[
        ("time", float), ("u_dps", float), ("q_dps", float), ("ra_ft", float), ("strut_ft", float),
        ("force_mode", np.int32)])
    lane = Lane(LaneParams(kp=2.0), FRAME_S)
    lane.reset(TRIM_DEG)
    expect = [lane.step(4.0, 0.5, 80.0, 0.0) for _ in range(100)]
    for name in ("fmi2", "fmi3"):
        fmpy.read_model_description(fmus[name], validate=True, validate_model_structure=True)
        result = fmpy.simulate_fmu(fmus[name], stop_time=1.0, step_size=FRAME_S, output_interval=FRAME_S,
                                   start_values={"kp": 2.0, "trim_order_deg": TRIM_DEG}, input=inputs)
        assert result["order_deg"][0] == TRIM_DEG
        # fmpy's steps are differences of its time grid (0.01 to the last bit or two): the law, which
        # takes its frame from the step, is then equal to rounding only.
        np.testing.assert_allclose(result["order_deg"][1:], expect, rtol=1e-12, atol=0)


# -- bit for bit -------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["fmi2", "fmi3"])
@pytest.mark.parametrize("params", [{}, OTHER_PARAMS], ids=["defaults", "other_params"])
def test_the_fmu_lane_equals_the_python_lane_bit_for_bit(fmus, stream, variant, params):
    reference = Lane(LaneParams(**params), FRAME_S)
    reference.reset(TRIM_DEG)
    expect = _run_python(reference, stream)
    cover = _coverage(expect, reference.p)
    assert all(cover.values()), cover  # the stream exercises every branch of the law
    lane = _law(fmus[variant], start=params).create()
    lane.reset(TRIM_DEG)
    got = _run_fmu(lane, stream)
    assert _first_difference(got, expect) is None
    lane.close()


def test_non_finite_samples_give_what_the_python_lane_gives(fmus, stream):
    u, q, ra, strut = (list(x) for x in (stream.u_dps, stream.q_dps, stream.ra_ft, stream.strut_ft))
    q[500:503] = [math.nan] * 3  # a NaN integrator from here on
    ra[1500] = math.inf
    strut[3400] = math.nan
    u[4000] = -math.inf
    bad = Stream(u, q, ra, strut)
    reference = Lane(LaneParams(), FRAME_S)
    reference.reset(0.0)
    lane = _law(fmus["fmi3"]).create()
    lane.reset(0.0)
    assert _first_difference(_run_fmu(lane, bad), _run_python(reference, bad)) is None


class _StaleQ(Lane):
    __slots__ = ("previous",)

    def step(self, u_dps, q_dps, ra_ft, strut_ft):
        q_law, self.previous = getattr(self, "previous", q_dps), q_dps
        return super().step(u_dps, q_law, ra_ft, strut_ft)


class _ModePrevStrut(Lane):
    __slots__ = ("previous",)

    def step(self, u_dps, q_dps, ra_ft, strut_ft):
        strut_mode, self.previous = getattr(self, "previous", strut_ft), strut_ft
        return super().step(u_dps, q_dps, ra_ft, strut_mode)


@pytest.mark.parametrize("defect", ["stale_q", "debounce_gt", "mode_prev_strut"])
def test_each_planted_defect_is_its_python_equivalent_and_not_the_law(fmus, stream, defect):
    params = LaneParams(**OTHER_PARAMS)
    if defect == "debounce_gt":  # frames > N is frames >= N + 1
        reference = Lane(params.model_copy(update={"ground_debounce_frames": params.ground_debounce_frames + 1}),
                         FRAME_S)
    else:
        reference = (_StaleQ if defect == "stale_q" else _ModePrevStrut)(params, FRAME_S)
    reference.reset(TRIM_DEG)
    law = Lane(params, FRAME_S)
    law.reset(TRIM_DEG)
    lane = _law(fmus[defect], start=OTHER_PARAMS).create()
    lane.reset(TRIM_DEG)
    got = _run_fmu(lane, stream)
    assert _first_difference(got, _run_python(reference, stream)) is None
    assert _first_difference(got, _run_python(law, stream), ("order",)) is not None


# -- reset, snapshot, force_mode ---------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["fmi2", "fmi3"])
def test_reset_flies_the_same_run_again(fmus, stream, variant):
    lane = _law(fmus[variant]).create()
    lane.reset(TRIM_DEG)
    first = _run_fmu(lane, stream)
    lane.reset(2.0)
    assert lane.observe()["integrator_deg"] == -2.0 and lane.observe()["mode"] == Mode.FLIGHT
    other = _run_fmu(lane, stream)
    lane.reset(TRIM_DEG)
    assert _first_difference(_run_fmu(lane, stream), first) is None
    assert other.order != first.order


@pytest.mark.parametrize("variant", ["fmi2", "fmi3"])
def test_a_restored_snapshot_flies_the_same_frames_every_time(fmus, stream, variant):
    law = _law(fmus[variant], start=OTHER_PARAMS)
    lane = law.create()
    lane.reset(TRIM_DEG)
    _run_fmu(lane, stream, range(0, 3300))  # into the bounces
    snap = lane.snapshot()
    assert isinstance(snap.state, bytes)
    rest = range(3300, len(stream))
    expect = _run_fmu(lane, stream, rest)
    for _ in range(3):
        lane.restore(snap)
        assert _first_difference(_run_fmu(lane, stream, rest), expect) is None
    other = law.create()  # a serialized state restores into another lane of the same FMU
    other.reset(0.0)
    other.restore(snap)
    assert _first_difference(_run_fmu(other, stream, rest), expect) is None
    with pytest.raises(LawError, match="before the first reset"):
        law.create().snapshot()


def test_a_snapshot_without_serialization_restores_into_its_own_lane(fmus, stream, tmp_path):
    path = edit_fmu(fmus["fmi2"], tmp_path / "no_serialize.fmu",
                    xml=sub_once('canSerializeFMUstate="true"', 'canSerializeFMUstate="false"'))
    law = _law(path)
    lane = law.create()
    lane.reset(TRIM_DEG)
    _run_fmu(lane, stream, range(0, 3300))
    snap = lane.snapshot()
    assert not isinstance(snap.state, bytes)
    expect = _run_fmu(lane, stream, range(3300, 4000))
    lane.restore(snap)
    lane.restore(snap)
    assert _first_difference(_run_fmu(lane, stream, range(3300, 4000)), expect) is None
    other = law.create()
    other.reset(TRIM_DEG)
    with pytest.raises(LawError, match="another lane"):
        other.restore(snap)


def _forced_blocks(n: int, seed: int) -> list[Mode]:
    rng = np.random.default_rng(seed)
    forced: list[Mode] = []
    while len(forced) < n:
        forced += [Mode(int(rng.integers(0, 3)))] * int(rng.integers(1, 200))
    return forced[:n]


@pytest.mark.parametrize("variant", ["fmi2", "fmi3"])
def test_forced_modes_run_as_the_attributions_forced_lane(fmus, stream, variant):
    forced = _forced_blocks(len(stream), 3)
    params = LaneParams(**OTHER_PARAMS)
    reference = Lane(params, FRAME_S)  # the attribution forces COM's modes on MON through Lane.force_mode
    reference.reset(TRIM_DEG)
    lane = _law(fmus[variant], start=OTHER_PARAMS).create()
    lane.reset(TRIM_DEG)
    got, expect = _run_both(lane, reference, stream, forced)
    assert got.mode == [int(m) for m in forced]
    assert _first_difference(got, expect) is None
    # The weight-on-wheels counters go on counting while the mode is forced.
    plain = Lane(params, FRAME_S)
    plain.reset(TRIM_DEG)
    assert _first_difference(got, _run_python(plain, stream), ("wow", "air")) is None


def _run_both(lane: FmuLane, reference: Lane, stream: Stream, forced: list) -> tuple[Run, Run]:
    """Run an FMU lane and a Python lane on ``stream``, both told force_mode(forced[k]) where it changes."""
    got, expect = Run([], [], [], [], [], [], []), Run([], [], [], [], [], [], [])
    for k in range(len(stream)):
        if k == 0 or forced[k] != forced[k - 1]:
            lane.force_mode(forced[k])
            reference.force_mode(forced[k])
        for run, law in ((got, lane), (expect, reference)):
            run.order.append(law.step(*stream.frame(k)))
            seen = law.observe()
            run.integrator.append(seen["integrator_deg"])
            run.mode.append(seen["mode"])
            run.bias.append(seen["bias_deg"])
            run.flare_time.append(seen["flare_time_s"])
            run.wow.append(seen["wow_frames"])
            run.air.append(seen["air_frames"])
    return got, expect


@pytest.mark.parametrize("variant", ["fmi2", "fmi3"])
def test_force_mode_and_back_runs_as_the_python_lane(fmus, stream, variant):
    forced: list = [None] * len(stream)
    forced[1000:1400] = [Mode.GROUND] * 400
    forced[3300:3500] = [Mode.FLIGHT] * 200
    forced[4000:4100] = [Mode.FLARE] * 100
    forced[4100:4150] = [Mode.GROUND] * 50
    reference = Lane(LaneParams(**OTHER_PARAMS), FRAME_S)
    reference.reset(TRIM_DEG)
    lane = _law(fmus[variant], start=OTHER_PARAMS).create()
    lane.reset(TRIM_DEG)
    got, expect = _run_both(lane, reference, stream, forced)
    assert _first_difference(got, expect) is None
    assert got.mode[1000:1400] == [Mode.GROUND] * 400 and got.mode[4000:4100] == [Mode.FLARE] * 100
    lane.force_mode(Mode.GROUND)
    lane.reset(TRIM_DEG)  # a reset returns to the law's own modes
    plain = Lane(LaneParams(**OTHER_PARAMS), FRAME_S)
    plain.reset(TRIM_DEG)
    assert _first_difference(_run_fmu(lane, stream, range(0, 500)), _run_python(plain, stream, range(0, 500))) is None
    with pytest.raises(LawError, match="None, 0, 1 or 2"):
        lane.force_mode(3)


def test_the_lane_follows_the_lane_law_contract(fmus):
    lane = _law(fmus["fmi3"]).create()
    assert isinstance(lane, LaneLaw)
    assert capabilities(lane) == {"snapshot": True, "force_mode": True}
    lane.reset(0.0)
    assert set(lane.observe()) == set(_law(fmus["fmi3"]).signals)
    lane.close()
    with pytest.raises(LawError, match="closed"):
        lane.reset(0.0)


def test_with_start_changes_only_the_start_values(fmus, stream):
    law = _law(fmus["fmi2"])
    other = law.with_start({"kp": 2.2}).with_start({"ground_debounce_frames": 12})
    assert other.identity == law.identity
    assert other.start == {"kp": 2.2, "ground_debounce_frames": 12}
    assert other.parameters == {**law.parameters, "kp": 2.2, "ground_debounce_frames": 12}
    reference = Lane(LaneParams(kp=2.2, ground_debounce_frames=12), FRAME_S)
    reference.reset(TRIM_DEG)
    lane = other.create()
    lane.reset(TRIM_DEG)
    assert _first_difference(_run_fmu(lane, stream), _run_python(reference, stream)) is None


# -- faults and bad FMUs -----------------------------------------------------------------------------


@pytest.mark.parametrize("variant", [f"fault_after_{FAULT_FRAME}", f"fmi3_fault_after_{FAULT_FRAME}"])
def test_a_failing_dostep_is_a_lane_fault_at_its_frame(fmus, stream, variant):
    lane = _law(fmus[variant]).create()
    for _ in range(2):  # and a reset recovers the lane
        lane.reset(TRIM_DEG)
        for k in range(FAULT_FRAME):
            lane.step(*stream.frame(k))
        with pytest.raises(LaneFault) as caught:
            lane.step(*stream.frame(FAULT_FRAME))
        message = str(caught.value)
        assert message.startswith(f"{fmus[variant].name}: doStep at t = 3 s returned fmi")
        assert "Error" in message and f"from frame {FAULT_FRAME} on" in message and "\n" not in message


BAD_FMUS = {
    # name: (base variant, edit of modelDescription.xml or None, rename of members or None, expected words)
    "missing_variable_fmi2": ("fmi2", sub_once(r'name="u_dps"', 'name="u_cmd_dps"'), None,
                              ["no variable 'u_dps'", "input"]),
    "missing_variable_fmi3": ("fmi3", sub_once(r'\s*<Float64 name="q_dps"[^>]*/>', ""), None,
                              ["no variable 'q_dps'"]),
    "mistyped_variable": ("fmi2", sub_once(r'(name="u_dps"[^>]*>\s*)<Real start="0.0" />', r'\1<Integer start="0" />'),
                          None, ["'u_dps' is Integer", "must be Real"]),
    "mistyped_mode_fmi3": ("fmi3", sub_once(r'<Int32 name="mode"', '<Boolean name="mode"'), None,
                           ["'mode' is Boolean", "Int32 or Float64"]),
    "wrong_causality_output": ("fmi2", sub_once(r'(name="order_deg" valueReference="30" causality=)"output"',
                                                r'\1"local"'), None, ["'order_deg' has causality 'local'", "output"]),
    "wrong_causality_input": ("fmi3", sub_once(r'(name="u_dps" valueReference="20" causality=)"input"',
                                               r'\1"output"'), None, ["'u_dps' has causality 'output'", "input"]),
    "other_platform_only": ("fmi2", None, lambda n: n.replace("binaries/linux64/", "binaries/win64/"),
                            ["no binary for this platform", "linux64", "win64"]),
    "step_size": ("fmi2", sub_once(r'stepSize="0.01"', 'stepSize="0.02"'), None,
                  ["stepSize is 0.02 s", "frame is 0.01 s"]),
    "fixed_internal_step": ("fmi3", sub_once(r'hasEventMode="false"', 'hasEventMode="false" fixedInternalStepSize="0.003"'),
                            None, ["fixedInternalStepSize 0.003", "does not divide"]),
    "fmi_version": ("fmi2", sub_once(r'fmiVersion="2.0"', 'fmiVersion="1.0"'), None, ["FMI version '1.0'"]),
    "model_exchange_only": ("fmi2", sub_once(r"<CoSimulation ([^>]*)>(?s:.*?)</CoSimulation>",
                                             r'<ModelExchange modelIdentifier="pitch_law" />'), None,
                            ["not a co-simulation FMU"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FMUS))
def test_a_bad_fmu_is_one_line_naming_the_file_and_the_cause(fmus, tmp_path, case):
    base, xml, rename, words = BAD_FMUS[case]
    path = edit_fmu(fmus[base], tmp_path / f"{case}.fmu", xml=xml or (lambda t: t), rename=rename or (lambda n: n))
    with pytest.raises(FmuError) as caught:
        _law(path)
    _assert_one_line(str(caught.value), path.name, words)


def _assert_one_line(message: str, source: str, words: list[str]) -> None:
    assert message.startswith(f"{source}: "), message
    assert "\n" not in message, message
    for word in words:
        assert word in message, (word, message)


def test_bytes_that_are_no_fmu_are_one_line(tmp_path):
    with pytest.raises(FmuError) as caught:
        FmuLaw.from_bytes(b"\x00corrupt" * 100, "lanes/bad.fmu", frame_s=FRAME_S)
    _assert_one_line(str(caught.value), "lanes/bad.fmu", ["not a zip archive"])
    path = tmp_path / "empty.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("resources/readme.txt", "no model description")
    with pytest.raises(FmuError) as caught:
        _law(path)
    _assert_one_line(str(caught.value), "empty.fmu", ["no modelDescription.xml"])


def test_a_truncated_model_description_is_one_line(fmus, tmp_path):
    path = edit_fmu(fmus["fmi2"], tmp_path / "truncated.fmu", xml=lambda text: text[: len(text) // 2])
    with pytest.raises(FmuError) as caught:
        _law(path)
    _assert_one_line(str(caught.value), "truncated.fmu", ["modelDescription.xml does not parse"])


@pytest.mark.parametrize(("start", "words"), [
    ({"kq": 1.0}, ["start: 'kq' is not a parameter", "kp"]),
    ({"ground_debounce_frames": 1.5}, ["ground_debounce_frames = 1.5", "Integer"]),
    ({"kp": "fast"}, ["kp = 'fast'", "Real"]),
    ({"kp": True}, ["kp = True", "Real"]),
    ({"trim_order_deg": 1.0}, ["'trim_order_deg' is the trim"]),
    ({"u_dps": 1.0}, ["'u_dps' is not a parameter"]),
])
def test_a_bad_start_value_is_one_line(fmus, start, words):
    with pytest.raises(FmuError) as caught:
        _law(fmus["fmi2"], start=start)
    _assert_one_line(str(caught.value), "pitch_law.fmu", words)
    with pytest.raises(FmuError):
        _law(fmus["fmi2"]).with_start(start)


def test_variables_map_toolkit_signals_to_other_fmu_names(fmus, stream, tmp_path):
    path = edit_fmu(fmus["fmi3"], tmp_path / "renamed.fmu",
                    xml=lambda t: sub_once('name="mode"', 'name="lane_mode"')(sub_once('name="u_dps"', 'name="u_cmd"')(t)))
    law = _law(path, variables={"u_dps": "u_cmd", "mode": "lane_mode"})
    assert "mode" in law.signals and "lane_mode" not in law.signals
    lane = law.create()
    lane.reset(TRIM_DEG)
    reference = Lane(LaneParams(), FRAME_S)
    reference.reset(TRIM_DEG)
    assert _first_difference(_run_fmu(lane, stream, range(0, 2000)),
                             _run_python(reference, stream, range(0, 2000))) is None
    with pytest.raises(FmuError) as caught:
        _law(path, variables={"u_dps": "u_cmd", "elevator": "order_deg"})
    _assert_one_line(str(caught.value), "renamed.fmu", ["'elevator' is not a toolkit signal"])
    with pytest.raises(FmuError) as caught:
        _law(path)
    _assert_one_line(str(caught.value), "renamed.fmu", ["no variable 'u_dps'"])


def test_an_fmu_without_the_optional_signals_still_flies(fmus, tmp_path):
    drop = r'\s*<Int32 name="{}"[^>]*/>'
    path = edit_fmu(fmus["fmi3"], tmp_path / "minimal.fmu",
                    xml=lambda t: sub_once(drop.format("force_mode"), "")(sub_once(r'\s*<Output valueReference="31" />', "")(
                        sub_once(r'\s*<InitialUnknown valueReference="31" />', "")(sub_once(drop.format("mode"), "")(t)))))
    law = _law(path)
    assert law.capabilities == {"snapshot": True, "force_mode": False}
    assert "mode" not in law.signals
    lane = law.create()
    lane.reset(0.0)
    lane.step(1.0, 0.0, 500.0, 0.0)
    with pytest.raises(LawError, match="no force_mode input"):
        lane.force_mode(Mode.FLARE)
    assert set(TOOLKIT_SIGNALS) >= {"mode", "force_mode"}


# -- cost --------------------------------------------------------------------------------------------


def test_per_step_cost_is_printed(fmus, stream):
    """Prints the cost of a frame: FmuLane.step (direct calls), fmpy's high-level calls, the Python
    Lane. Never fails on a timing."""
    from fmpy.fmi2 import FMU2Slave

    n = 20000
    frames = [stream.frame(k % len(stream)) for k in range(n)]
    lines = []
    for variant in ("fmi2", "fmi3"):
        lane = _law(fmus[variant]).create()
        lane.reset(TRIM_DEG)
        step = lane.step
        t0 = time.perf_counter()
        for frame in frames:
            step(*frame)
        lines.append(f"FmuLane.step ({variant}): {(time.perf_counter() - t0) / n * 1e6:.2f} us")
        lane.close()
    lane_py = Lane(LaneParams(), FRAME_S)
    lane_py.reset(TRIM_DEG)
    step = lane_py.step
    t0 = time.perf_counter()
    for frame in frames:
        step(*frame)
    lines.append(f"Lane.step (Python): {(time.perf_counter() - t0) / n * 1e6:.2f} us")

    import fmpy

    folder = fmpy.extract(str(fmus["fmi2"]))
    md = fmpy.read_model_description(folder)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="pitch_law", instanceName="cost")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    t0 = time.perf_counter()
    for k, frame in enumerate(frames[:5000]):
        slave.setReal([20, 21, 22, 23], list(frame))
        slave.doStep(k * FRAME_S, FRAME_S)
        slave.getReal([30, 32, 33, 34])
        slave.getInteger([31, 35, 36])
    lines.append(f"fmpy high-level setReal/doStep/getReal/getInteger: {(time.perf_counter() - t0) / 5000 * 1e6:.2f} us")
    slave.terminate()
    slave.fmi2FreeInstance(slave.component)
    print("\nper-step cost:\n  " + "\n  ".join(lines))
