"""Fault scripts: strict parsing, and each fault does what its name says."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from neurotrack.sim.faults import FAULT_KINDS, Fault, FaultFileError, FaultSchedule
from neurotrack.sim.plant import Plant, PlantConfig

from neurotrack.geometry import Command, Pose
from neurotrack.rover import RoverLimits, RoverParams

DATA = Path(__file__).resolve().parents[2] / "sim" / "data"
IDEAL = RoverParams(lag_k=None, limits=RoverLimits())


ORIGIN = Pose(0.0, 0.0, 0.0)


def _plant(*faults: Fault, start: Pose = ORIGIN, boot_mode: str = "GUIDED") -> Plant:
    plant = Plant(PlantConfig(rover=IDEAL, physics_hz=100.0, start=start),
                  FaultSchedule(faults), boot_mode=boot_mode)
    plant.set_armed(True)
    return plant


# -- parsing ------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(DATA.glob("faults_*.yaml")), ids=lambda p: p.name)
def test_the_example_fault_files_load(path: Path) -> None:
    assert FaultSchedule.load(path).faults


def test_the_full_example_uses_every_fault_once() -> None:
    schedule = FaultSchedule.load(DATA / "faults_example.yaml")
    assert sorted(f.kind for f in schedule.faults) == sorted(FAULT_KINDS)


def test_an_unknown_fault_names_itself_the_entry_its_line_and_the_valid_names() -> None:
    text = (
        "faults:\n  - {fault: pose_dropout, at_s: 1, duration_s: 1}\n"
        "  - {fault: gremlins, at_s: 2}\n"
    )
    with pytest.raises(FaultFileError) as info:
        FaultSchedule.parse(text, source="f.yaml")
    message = str(info.value)
    assert "f.yaml" in message
    assert "faults[1]" in message
    assert "line 3" in message
    assert "'gremlins'" in message
    assert "pose_dropout" in message
    assert "wheel_slip" in message


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ("{fault: pose_dropout, at_s: 1}", "needs duration_s"),
        ("{fault: pose_dropout, duration_s: 1}", "needs at_s"),
        ("{fault: pose_dropout, at_s: -1, duration_s: 1}", "'at_s' must be >= 0"),
        ("{fault: pose_dropout, at_s: 1, duration_s: 0}", "'duration_s' must be > 0"),
        ("{fault: pose_dropout, at_s: soon, duration_s: 1}", "'at_s' must be a finite number"),
        ("{fault: pose_dropout, at_s: .nan, duration_s: 1}", "'at_s' must be a finite number"),
        ("{fault: pose_dropout, at_s: 1, duration_s: 1, probability: 1}", "unknown key"),
        ("{fault: burst_loss, at_s: 1, duration_s: 1, probability: 2}", "'probability'"),
        ("{fault: wheel_slip, at_s: 1, duration_s: 1, factor: 0}", "'factor'"),
        ("{fault: mode_change, at_s: 1, mode: TURBO}", "unknown mode 'TURBO'"),
        ("{fault: reboot, at_s: 1, downtime_s: 100}", "'downtime_s'"),
        ("just a string", "must be a mapping"),
    ],
)
def test_a_bad_entry_is_an_error_naming_the_key_and_the_reason(entry: str, needle: str) -> None:
    with pytest.raises(FaultFileError, match=needle) as info:
        FaultSchedule.parse(f"faults:\n  - {entry}\n")
    assert "faults[0] (line 2)" in str(info.value)


@pytest.mark.parametrize("text", ["- {fault: reboot, at_s: 1}\n", "faults: 3\n", "faults: [\n",
                                  "other: []\n"])
def test_a_file_that_is_not_a_fault_script_is_an_error(text: str) -> None:
    with pytest.raises(FaultFileError):
        FaultSchedule.parse(text)


def test_an_empty_file_is_no_faults() -> None:
    assert FaultSchedule.parse("").faults == ()
    assert FaultSchedule.parse("faults:\n").faults == ()


def test_a_missing_file_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(FaultFileError, match=r"nope\.yaml"):
        FaultSchedule.load(tmp_path / "nope.yaml")


# -- effects --------------------------------------------------------------------


def test_pose_dropout_silences_the_pose_only_inside_its_window() -> None:
    plant = _plant(Fault("pose_dropout", at_s=1.0, duration_s=0.5))
    assert plant.measure(0.99) is not None
    assert plant.measure(1.0) is None
    assert plant.measure(1.49) is None
    assert plant.measure(1.5) is not None


def test_burst_loss_loses_messages_only_inside_its_window() -> None:
    plant = _plant(Fault("burst_loss", at_s=1.0, duration_s=1.0, probability=1.0))
    assert not any(plant.drop_message(0.5) for _ in range(100))
    assert all(plant.drop_message(1.5) for _ in range(100))
    assert not any(plant.drop_message(2.0) for _ in range(100))


def test_latency_spike_adds_its_latency_to_the_pose() -> None:
    plant = _plant(Fault("latency_spike", at_s=1.0, duration_s=1.0, latency_s=0.4))
    plant.command(Command(1.0, 0.0), 0.0)
    before = plant.measure(0.9)
    during = plant.measure(1.5)
    after = plant.measure(2.5)
    assert before is not None
    assert during is not None
    assert after is not None
    assert before.sample_t_s == pytest.approx(0.9)
    assert during.sample_t_s == pytest.approx(1.1)
    assert during.pose.x == pytest.approx(1.1)
    assert after.sample_t_s == pytest.approx(2.5)


def test_pose_jump_offsets_the_measured_pose_but_not_the_rover() -> None:
    jump = Fault("pose_jump", at_s=1.0, duration_s=1.0, dx_m=3.0, dy_m=-2.0, dtheta_rad=0.5)
    plant = _plant(jump)
    during = plant.measure(1.5)
    after = plant.measure(2.5)
    assert during is not None
    assert after is not None
    assert (during.pose.x, during.pose.y, during.pose.theta) == pytest.approx((3.0, -2.0, 0.5))
    assert (after.pose.x, after.pose.y, after.pose.theta) == (0.0, 0.0, 0.0)
    assert (plant.state.x, plant.state.y) == (0.0, 0.0)


def test_a_pose_jump_without_duration_stays() -> None:
    schedule = FaultSchedule.parse("faults:\n  - {fault: pose_jump, at_s: 1, dx_m: 1}\n")
    assert schedule.faults[0].duration_s == math.inf
    assert schedule.pose_offset(1e6) == (1.0, 0.0, 0.0)


def test_wheel_slip_slows_the_rover_only_inside_its_window() -> None:
    plant = _plant(Fault("wheel_slip", at_s=1.0, duration_s=1.0, factor=0.5))
    plant.command(Command(1.0, 0.0), 0.0)
    plant.advance_to(3.0)
    assert plant.state.x == pytest.approx(1.0 + 0.5 + 1.0, abs=1e-9)


def test_corrupt_frames_are_drawn_only_inside_the_window() -> None:
    plant = _plant(Fault("corrupt_frames", at_s=1.0, duration_s=1.0, probability=1.0))
    assert not any(plant.corrupt_frame(0.5) for _ in range(100))
    assert all(plant.corrupt_frame(1.5) for _ in range(100))
    assert [f.kind for f in plant.active_faults(1.5)] == ["corrupt_frames"]


def test_mode_change_takes_the_vehicle_out_of_guided_and_stops_it() -> None:
    plant = _plant(Fault("mode_change", at_s=1.0, mode="MANUAL"))
    plant.command(Command(1.0, 0.0), 0.0)
    plant.advance_to(0.9)
    assert plant.mode == "GUIDED"
    plant.advance_to(3.0)
    assert plant.mode == "MANUAL"
    assert plant.state.x == pytest.approx(1.0)
    assert plant.armed


def test_reboot_disarms_into_the_boot_mode_is_silent_for_its_downtime_and_keeps_the_rover() -> None:
    plant = _plant(Fault("reboot", at_s=1.0, downtime_s=2.0), start=Pose(4.0, 5.0, 1.0),
                   boot_mode="MANUAL")
    plant.set_mode("GUIDED")
    plant.command(Command(1.0, 0.0), 0.0)
    plant.advance_to(1.0)
    moved = (plant.state.x, plant.state.y)
    assert plant.boot_count == 0
    assert plant.measure(2.0) is None  # silent while rebooting
    assert plant.is_down(2.9)
    assert plant.boot_count == 1
    assert plant.boot_t_s == 1.0
    assert plant.mode == "MANUAL"
    assert not plant.armed
    assert plant.measure(3.0) is not None
    assert (plant.state.x, plant.state.y) == pytest.approx(moved)
    assert plant.state.v == 0.0


def test_a_pose_freeze_is_in_force_for_its_duration_only() -> None:
    schedule = FaultSchedule.parse(
        "faults:\n  - {fault: pose_freeze, at_s: 2.0, duration_s: 1.5}\n")
    assert [schedule.pose_freeze(t) for t in (1.9, 2.0, 3.4, 3.5)] == [False, True, True, False]
