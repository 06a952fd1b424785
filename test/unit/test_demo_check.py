"""fjr demo's offline bags and its DDS check (demo/offline.py, demo/check.py), without DDS.

The offline bag must read as a recorded run (the analysis takes it for one), and the check must
fail loudly, in one line naming the topic, field and time, on any difference from it.
"""

from pathlib import Path

import numpy as np
import pytest

from fjr_control import wire
from fjr_control.analysis.bagdata import read_run
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.demo.check import RTOL, Topic, check_bags, compare_topics, dds_check_line, read_topics
from fjr_control.demo.errors import DdsCheckError, DemoError
from fjr_control.demo.offline import BagMessages, write_offline_bag
from fjr_control.demo.report import write_demo
from fjr_control.scenario import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "config" / "paper.yaml"

DURATION = 0.02  # s: 201 steps at the paper's 0.1 ms
STEPS = 201


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def offline_bag(scenario, tmp_path_factory):
    bag = tmp_path_factory.mktemp("offline") / "asmc"
    run = write_offline_bag(scenario, control_mode="asmc", duration=DURATION, bag=bag)
    assert run.states == STEPS
    return bag


def test_the_offline_bag_reads_as_the_offline_loop_ran(scenario, offline_bag):
    result = run_closed_loop(scenario.controller, scenario.rig, duration=DURATION, stamp_time=True)
    run = read_run(offline_bag)
    assert run.message_counts == dict.fromkeys(wire.RUN_TOPICS, STEPS)
    assert run.state is not None and run.truth is not None and run.command_effort is not None
    np.testing.assert_array_equal(run.state.columns["u"], result.series["u"])
    np.testing.assert_array_equal(run.state.columns["f_hat"], result.series["f_hat"])
    np.testing.assert_array_equal(run.command_effort, result.series["u"])
    for name in ("x1", "x2", "x3", "x4", "f", "m"):
        np.testing.assert_array_equal(run.truth.columns[name], result.series[name])
    assert set(run.state.columns) == set(wire.CONTROLLER_STATE_LAYOUT.fields)
    assert np.all(run.state.columns["mode"] == wire.CONTROL_MODE_CODES["asmc"])
    np.testing.assert_array_equal(run.state.stamp_ns, np.arange(STEPS) * wire.seconds_ns(scenario.rig.period))


def test_the_nodes_stamp_time_changes_the_loop_by_round_off_only(scenario):
    rig_time = run_closed_loop(scenario.controller, scenario.rig, duration=DURATION)
    stamp_time = run_closed_loop(scenario.controller, scenario.rig, duration=DURATION, stamp_time=True)
    for name in ("x1", "x2", "x3", "x4", "u"):
        np.testing.assert_allclose(stamp_time.series[name], rig_time.series[name], rtol=1e-9, atol=1e-12)


def test_a_run_equals_itself_and_the_result_is_one_line(offline_bag):
    assert check_bags(offline_bag, offline_bag, states=STEPS) == STEPS
    line = dds_check_line({"asmc": STEPS, "pi": STEPS})
    assert line == f"DDS check: {2 * STEPS} steps over DDS equal the offline loop to 1e-9 (asmc {STEPS}, pi {STEPS})"


def _perturbed(topics, name, field, stamp, factor):
    topic = topics[name]
    i = topic.fields.index(field)
    values = list(topic.by_stamp[stamp])
    values[i] *= factor
    return {**topics, name: Topic(topic.fields, {**topic.by_stamp, stamp: tuple(values)})}


@pytest.mark.parametrize(
    ("name", "field"),
    [
        (wire.CONTROLLER_STATE, "f_hat"),
        (wire.CONTROLLER_STATE, "e3"),
        (wire.JOINT_COMMANDS, "effort/motor_joint"),
        (wire.JOINT_STATES, "velocity/link_joint"),
        (wire.GROUND_TRUTH, "x4"),
    ],
)
def test_a_field_that_differs_by_more_than_the_tolerance_fails_naming_it(offline_bag, name, field):
    topics = read_topics(offline_bag)
    stamp = sorted(topics[name].by_stamp)[150]
    assert topics[name].by_stamp[stamp][topics[name].fields.index(field)] != 0.0
    with pytest.raises(DdsCheckError) as caught:
        compare_topics(_perturbed(topics, name, field, stamp, 1 + 100 * RTOL), topics)
    text = str(caught.value)
    assert "\n" not in text and name in text and field in text and f"t = {stamp * 1e-9:.6g} s" in text
    # Round-off far below the tolerance is no difference.
    assert compare_topics(_perturbed(topics, name, field, stamp, 1 + RTOL / 100), topics) == STEPS


def test_a_step_missing_from_either_run_fails(offline_bag):
    topics = read_topics(offline_bag)
    commands = topics[wire.JOINT_COMMANDS]
    last = max(commands.by_stamp)
    fewer = {
        **topics,
        wire.JOINT_COMMANDS: Topic(commands.fields, {k: v for k, v in commands.by_stamp.items() if k != last}),
    }
    with pytest.raises(DdsCheckError, match=r"joint_commands: 1 stamps in one run only.*only offline"):
        compare_topics(fewer, topics)
    with pytest.raises(DdsCheckError, match="recorded no fjr_plant_sim/ground_truth"):
        compare_topics({k: v for k, v in topics.items() if k != wire.GROUND_TRUTH}, topics)


def test_a_bag_with_fewer_states_than_the_run_published_fails(offline_bag):
    with pytest.raises(DdsCheckError, match=f"holds {STEPS} of the run's {STEPS + 1} states"):
        check_bags(offline_bag, offline_bag, states=STEPS + 1)


class _SlipOnce(BagMessages):
    """A loop whose command at one step is not the law's: what a node that differed would record."""

    def step(self, rig, x_meas, out, *, f, m):
        if out is not None and rig.step_index == 120:
            out = out._replace(u=out.u * (1 + 1e-6))
        super().step(rig, x_meas, out, f=f, m=m)


def test_a_bag_whose_command_differs_at_one_step_fails_the_check(scenario, offline_bag, tmp_path, monkeypatch):
    monkeypatch.setattr("fjr_control.demo.offline.BagMessages", _SlipOnce)
    slipped = tmp_path / "slipped"
    write_offline_bag(scenario, control_mode="asmc", duration=DURATION, bag=slipped)
    with pytest.raises(DdsCheckError, match=r"DDS check: joint_commands effort/motor_joint at t = 0\.012 s"):
        check_bags(slipped, offline_bag, states=STEPS)


def test_the_pi_baselines_nan_estimates_agree_with_nan(scenario, tmp_path):
    bag = tmp_path / "pi"
    write_offline_bag(scenario, control_mode="pi", duration=DURATION, bag=bag)
    topics = read_topics(bag)
    assert all(
        np.isnan(v[topics[wire.CONTROLLER_STATE].fields.index("f_hat")])
        for v in topics[wire.CONTROLLER_STATE].by_stamp.values()
    )
    assert check_bags(bag, bag, states=STEPS) == STEPS


@pytest.mark.parametrize("seconds", [0.0, -0.1, float("nan")])
def test_a_dds_check_of_no_time_is_refused_before_anything_runs(seconds, tmp_path):
    output = tmp_path / "demo"
    with pytest.raises(InvalidArgumentError, match="--dds-check must be > 0"):
        write_demo(scenario_path=PAPER, output=output, duration=1.0, storage="sqlite3", dds_check=seconds)
    assert not output.exists()


def test_a_scenario_the_offline_loop_does_not_model_is_sent_to_dds(tmp_path):
    scenario = tmp_path / "disarmed.yaml"
    text = PAPER.read_text().replace("    control_mode: asmc\n", "    control_mode: asmc\n    start_enabled: false\n")
    scenario.write_text(text)
    with pytest.raises(InvalidArgumentError, match=r"does not model start_enabled false of fjr_controller: .*--dds"):
        write_demo(scenario_path=scenario, output=tmp_path / "demo", duration=1.0, storage="sqlite3")
    assert not (tmp_path / "demo").exists()


def test_a_dds_check_of_an_unknown_mode_is_refused(tmp_path):
    with pytest.raises(InvalidArgumentError, match="--dds-check-modes must be some of asmc, pi"):
        write_demo(
            scenario_path=PAPER, output=tmp_path / "demo", duration=1.0, storage="sqlite3", dds_check_modes=("lqr",)
        )


def test_after_the_saturation_watchdog_trips_the_bag_has_zero_commands_and_no_records(tmp_path):
    # A 1 N m limit clips every step of the PI baseline's start (about 12 N m asked): the watchdog (the
    # node's default saturation_disarm over a shortened window) trips, and the node answers zero without a record.
    text = PAPER.read_text().replace("  effort_limit: 1.0e+6", "  effort_limit: 1.0")
    text = text.replace("    control_mode: asmc\n", "    control_mode: asmc\n    saturation_window: 0.005\n")
    path = tmp_path / "clipped.yaml"
    path.write_text(text)
    bag = tmp_path / "clipped"
    write_offline_bag(load_scenario(path), control_mode="pi", duration=DURATION, bag=bag)
    topics = read_topics(bag)
    records, commands = topics[wire.CONTROLLER_STATE].by_stamp, topics[wire.JOINT_COMMANDS].by_stamp
    assert len(commands) == STEPS and 0 < len(records) < STEPS
    tripped = max(records)
    assert all(u != 0.0 for stamp, (u,) in commands.items() if stamp <= tripped)
    assert all(u == 0.0 for stamp, (u,) in commands.items() if stamp > tripped)
    assert set(records) == {stamp for stamp in commands if stamp <= tripped}


def test_a_run_that_diverges_offline_fails_the_demo_as_the_sim_would(tmp_path):
    # The report's gains diverge at a 1 ms period (eta T = 2): the sim node stops with status 1 there.
    path = tmp_path / "coarse.yaml"
    path.write_text(PAPER.read_text().replace("    period: 1.0e-4", "    period: 1.0e-3"))
    with pytest.raises(DemoError, match=r"^the asmc run diverged at t = .* in the offline loop$"):
        write_offline_bag(load_scenario(path), control_mode="asmc", duration=1.0, bag=tmp_path / "coarse")
