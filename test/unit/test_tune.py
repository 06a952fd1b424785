"""``fjr tune``: Optuna ask-and-tell over batched runs, resumable, the same on a Dask cluster; its outputs."""

import csv
import math
import shutil
from pathlib import Path

import pytest
import yaml
from harness.bags import fjr
from harness.shared import computed_once

from fjr_control.batch.loop import MemberResult
from fjr_control.cli import main
from fjr_control.scenario import from_params, load_scenario
from fjr_control.tuning import SEARCH_SPACE, pareto_front, perturbed_rigs, score

RIG = Path(__file__).resolve().parents[2] / "config" / "rig_1khz.yaml"
# The hand-tuned rig controller: 31 functions (not one of the candidates below) on the rig's differenced
# velocities, whose members score bit for bit alike in any batch (a Kalman member's last bits depend on
# its batch, doc/tuning.md).
HANDTUNED = Path(__file__).resolve().parents[1] / "fixtures" / "handtuned" / "rig_1khz.yaml"
TINY = ["--duration", "0.3", "--window", "0.1", "--perturbations", "2", "--batch", "2", "--max-clipped", "1"]


@pytest.fixture(scope="module")
def tiny_tune(tmp_path_factory):
    """``fjr tune`` of the rig file, budget 4, with ``--report`` and ``--output``: (exit status, stderr,
    report, output). Shared, computed once: the tests read it; the one that resumes it resumes a copy."""
    directory = tmp_path_factory.mktemp("tiny_tune")  # kept to the session's end, read by every worker
    report, output = directory / "report", directory / "tuned.yaml"

    def run():
        out = fjr("tune", RIG, *TINY, "--budget", "4", "--report", report, "--output", output, check=False)
        return out.returncode, out.stderr, report, output

    return computed_once("tiny_tune", run, tmp_path_factory)


@pytest.mark.slow
def test_tune_writes_a_report_and_a_params_file_that_overrides_the_scenario(tmp_path, tiny_tune):
    code, err, report, output = tiny_tune
    assert code == 0, err
    rows = list(csv.DictReader((report / "trials.csv").open()))
    assert [int(r["trial"]) for r in rows] == [0, 1, 2, 3]
    own = load_scenario(RIG).controller
    # Trial 0 is the scenario's own gains: the point the report compares with.
    assert all(float(rows[0][k.field]) == getattr(own, k.field) for k in SEARCH_SPACE)
    assert (report / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Chosen: trial" in (report / "summary.md").read_text()
    # --output on top of the scenario's own file, as --params-file twice would apply them.
    tuned = yaml.safe_load(output.read_text())["fjr_controller"]["ros__parameters"]
    assert set(tuned) == {
        "lambda",
        "eta",
        "gamma_f",
        "accel_bias_gain",
        "accel_bias_observer_gain",
        "adaptation_leakage",
    }
    document = yaml.safe_load(RIG.read_text())
    merged = {**document["fjr_controller"]["ros__parameters"], **tuned}
    scenario = from_params(merged, document["fjr_plant_sim"]["ros__parameters"])
    assert scenario.controller.lambda_ == tuned["lambda"] and scenario.controller.eta == tuned["eta"]
    chosen = min((r for r in rows if r["feasible"] == "True"), key=lambda r: float(r["worst_rms_error"]))
    assert float(chosen["lambda_"]) == tuned["lambda"]
    assert "fjr tune" in output.read_text().splitlines()[2]
    # The study is in report/study.db: the same command with a larger budget resumes it (in a copy:
    # the shared report stays as written).
    resumed = shutil.copytree(report, tmp_path / "report")
    assert main(["tune", str(RIG), *TINY, "--budget", "6", "--report", str(resumed)]) == 0
    again = list(csv.DictReader((resumed / "trials.csv").open()))
    assert len(again) == 6 and again[:4] == rows


@pytest.mark.slow
def test_tune_on_a_dask_cluster_scores_the_same_trials(tmp_path, tiny_tune):
    from distributed import LocalCluster

    code, err, local, _ = tiny_tune  # the same command in this process (its --output changes no trial)
    assert code == 0, err
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        remote = tmp_path / "remote"
        args = ["tune", str(RIG), *TINY, "--budget", "4", "--report", str(remote)]
        assert main([*args, "--scheduler", cluster.scheduler_address]) == 0
        assert "run_chunk" in cluster.scheduler.task_prefixes
    assert (remote / "trials.csv").read_bytes() == (local / "trials.csv").read_bytes()


def test_perturbed_rigs_span_the_model_error_noise_and_delay():
    scenario = load_scenario(RIG)
    rigs = perturbed_rigs(scenario, perturbations=4, model_error=0.3, angle_noise=0.5)
    nominal = scenario.controller.nominal
    assert rigs[0] == scenario.rig
    for rig in rigs[1:4]:
        ratios = [getattr(rig.plant, n) / getattr(nominal, n) for n in ("link_inertia", "stiffness", "mass")]
        assert all(math.isclose(abs(r - 1.0), 0.3) for r in ratios) and rig.angle_noise_counts == 0.5
    assert len({r.seed for r in rigs[1:]}) == 4
    assert rigs[4].delay_periods == scenario.rig.delay_periods + 1


def _result(rms, tv, clipped=0.0, diverged=False):
    return MemberResult(rms, rms * 3, 1.0, tv, clipped, diverged)


def test_the_score_is_the_worst_case_and_a_divergence_is_infeasible():
    s = score([_result(1e-3, 10.0), _result(4e-3, 5.0), _result(2e-3, 30.0, clipped=0.2)], scenarios=1)
    assert (s.worst_rms, s.worst_chatter, s.worst_clipped, s.diverged) == (4e-3, 30.0, 0.2, 0)
    assert s.feasible(max_chatter=math.inf, max_clipped=0.2) and not s.feasible(max_chatter=20.0, max_clipped=0.2)
    bad = score([_result(1e-3, 10.0), _result(math.inf, 5.0, diverged=True)], scenarios=2)
    assert bad.worst_rms == math.inf and bad.per_scenario_rms == (1e-3, math.inf) and bad.diverged == 1
    assert not bad.feasible(max_chatter=math.inf, max_clipped=1.0)


def test_pareto_front_keeps_the_undominated_points():
    points = [(1.0, 5.0), (2.0, 2.0), (3.0, 3.0), (0.5, 9.0), (2.0, 1.0)]
    assert pareto_front(points) == [3, 0, 4]


@pytest.mark.slow
def test_the_basis_is_searched_over_its_candidates_and_each_trial_is_scored_with_its_own(tmp_path, capsys):
    from fjr_control.batch.engine import evaluate
    from fjr_control.tuning import STAMP_JITTER, STATE_LOSS, parse_basis, trial_members

    report, output = tmp_path / "report", tmp_path / "tuned.yaml"
    candidates = ["15@2pi/5", "13@2pi/1.3"]
    args = ["tune", str(HANDTUNED), *TINY, "--budget", "6", "--report", str(report), "--output", str(output)]
    assert main([*args, *(a for c in candidates for a in ("--basis", c))]) == 0, capsys.readouterr().err
    rows = list(csv.DictReader((report / "trials.csv").open()))
    own = load_scenario(HANDTUNED).controller
    # Trial 0 is the file's controller, basis included; the others draw from the three candidates.
    assert (int(rows[0]["basis_count"]), float(rows[0]["basis_period"])) == (own.basis_count, own.basis_period)
    allowed = {(own.basis_count, own.basis_period)} | {
        (b.count, b.period) for b in (parse_basis(c) for c in candidates)
    }
    drawn = {(int(r["basis_count"]), float(r["basis_period"])) for r in rows}
    assert drawn <= allowed and len(drawn) >= 2
    # A trial's score is that of its gains and basis run directly: the choice reaches the controller.
    scenario = load_scenario(HANDTUNED)
    for row in rows:
        values = {k.field: float(row[k.field]) for k in SEARCH_SPACE}
        values |= {"basis_count": int(row["basis_count"]), "basis_period": float(row["basis_period"])}
        members = trial_members(
            values, [scenario], perturbations=2, model_error=0.3, stamp_jitter=STAMP_JITTER, state_loss=STATE_LOSS
        )
        s = score(evaluate(members, duration=0.3, window=0.1), scenarios=1)
        assert float(row["worst_rms_error"]) == s.worst_rms
    tuned = yaml.safe_load(output.read_text())["fjr_controller"]["ros__parameters"]
    assert {"basis_count", "basis_period"} <= set(tuned)
    assert isinstance(tuned["basis_count"], int)


def test_a_basis_is_count_at_period_and_bad_ones_are_refused():
    import pytest

    from fjr_control.core.errors import InvalidArgumentError
    from fjr_control.tuning import Basis, parse_basis

    assert parse_basis("117@2pi/1.3") == Basis(117, 2 * math.pi / 1.3)
    assert parse_basis("31@1.5") == Basis(31, 1.5)
    b = Basis(31, 2 * math.pi / 5)
    assert parse_basis(b.label) == b  # the label Optuna stores parses back to the same float
    for bad in ("31", "x@1", "31@-1", "0@1", "31@2pi/0", "31@nan"):
        with pytest.raises(InvalidArgumentError, match="COUNT@PERIOD"):
            parse_basis(bad)


@pytest.mark.slow  # a tune of two trials
def test_a_params_file_goes_on_top_of_every_scenario(tmp_path):
    from fjr_control.commands.tune import overlay
    from fjr_control.core.errors import FjrError

    extra = tmp_path / "kalman.yaml"
    extra.write_text("fjr_controller:\n  ros__parameters:\n    state_estimator: kalman\n    lambda: 150.0\n")
    base = load_scenario(RIG)
    top = overlay(base, extra)
    assert top.controller.state_estimator == "kalman" and top.controller.lambda_ == 150.0
    assert top.controller.eta == base.controller.eta and top.rig == base.rig
    report = tmp_path / "report"
    args = ["tune", str(RIG), *TINY, "--budget", "2", "--report", str(report), "--params-file", str(extra)]
    assert main(args) == 0
    rows = list(csv.DictReader((report / "trials.csv").open()))
    assert float(rows[0]["lambda_"]) == 150.0  # trial 0: the scenario's gains with the file on top
    bad = tmp_path / "bad.yaml"
    bad.write_text("other: {}\n")
    import pytest

    with pytest.raises(FjrError, match="fjr_controller"):
        overlay(base, bad)


def test_the_tuned_rig_setting_carries_the_kalman_file_s_estimator():
    config = RIG.parent
    tuned = yaml.safe_load((config / "overlays" / "rig_1khz_tuned.yaml").read_text())["fjr_controller"][
        "ros__parameters"
    ]
    kalman = yaml.safe_load((config / "overlays" / "rig_1khz_kalman.yaml").read_text())["fjr_controller"][
        "ros__parameters"
    ]
    assert {k: tuned[k] for k in kalman} == kalman  # the same estimator the study ran with
    from fjr_control.commands.tune import overlay

    for name in ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml"):
        scenario = overlay(load_scenario(config / name), config / "overlays" / "rig_1khz_tuned.yaml")
        assert scenario.controller.state_estimator == "kalman"
        c = scenario.controller
        assert c.basis_count == tuned["basis_count"] and c.lambda_ == tuned["lambda"]


def test_the_rig_files_carry_the_tuned_setting_and_the_fixtures_their_old_controllers():
    """config/rig_1khz*.yaml share one controller section that has every value of the tuned overlay; the
    hand-tuned fixtures are the same scenarios (rig sections equal) with the controller the tune started from."""
    config = RIG.parent
    names = ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml")
    tuned = yaml.safe_load((config / "overlays" / "rig_1khz_tuned.yaml").read_text())["fjr_controller"][
        "ros__parameters"
    ]
    sections = []
    for name in names:
        document = yaml.safe_load((config / name).read_text())
        fixture = yaml.safe_load((HANDTUNED.parent / name).read_text())
        assert fixture["fjr_plant_sim"] == document["fjr_plant_sim"], name
        ours, old = document["fjr_controller"]["ros__parameters"], fixture["fjr_controller"]["ros__parameters"]
        assert {k: ours[k] for k in tuned} == tuned, name
        assert old["basis_count"] == 31 and old["lambda"] == 100.0, name  # what the fixtures' tests were built on
        assert set(old) <= set(ours) and {k for k in old if old[k] != ours[k]} <= set(tuned), name
        sections.append(ours)
    assert all(section == sections[0] for section in sections)
    assert "fjr tune" in (config / "rig_1khz.yaml").read_text()


def test_fjr_tune_scores_on_a_rigs_clock_and_wire_in_one_batch():
    from fjr_control.batch.loop import group_key
    from fjr_control.tuning import STAMP_JITTER, STATE_LOSS, trial_members

    scenario = load_scenario(RIG)
    rigs = perturbed_rigs(
        scenario, perturbations=4, model_error=0.3, angle_noise=0.5, stamp_jitter=STAMP_JITTER, state_loss=STATE_LOSS
    )
    assert (STAMP_JITTER, STATE_LOSS) == (0.05, 0.01)
    assert all(r.stamp_jitter == 0.05 * scenario.rig.period and r.state_loss == 0.01 for r in rigs)
    assert len({r.seed for r in rigs}) == 1  # one clock and wire: one batch
    assert rigs[1].plant != rigs[2].plant and rigs[4].delay_periods == scenario.rig.delay_periods + 1
    members = trial_members(
        {}, [scenario], perturbations=4, model_error=0.3, stamp_jitter=STAMP_JITTER, state_loss=STATE_LOSS
    )
    assert len({group_key(m) for m in members if m.rig.delay_periods == scenario.rig.delay_periods}) == 1
    # Without them, today's rigs.
    assert perturbed_rigs(scenario, perturbations=4, model_error=0.3, angle_noise=0.5)[0] == scenario.rig


# --- the perturbed plants of a digital twin: widened by the identified stds ------------------------
RELATIVE_STDS = {"link_inertia": 0.02, "stiffness": 0.01, "mass": 0.004}  # of each nominal value


def _with_stds(tmp_path, stds):
    """RIG's file with an ``fjr_identify`` section of ``stds`` (by parameter name), as a twin has."""
    document = yaml.safe_load(RIG.read_text())
    document["fjr_identify"] = {"ros__parameters": {f"{name}_std": value for name, value in stds.items()}}
    path = tmp_path / "twin.yaml"
    path.write_text(yaml.safe_dump(document))
    return load_scenario(path)


def test_identified_stds_widen_each_perturbed_parameter_to_its_own_corner(tmp_path):
    nominal = load_scenario(RIG).controller.nominal
    stds = {name: r * getattr(nominal, name) for name, r in RELATIVE_STDS.items()}
    stds["rotor_inertia"] = 0.05 * nominal.rotor_inertia  # J is not an axis of the box: it stays
    twin = _with_stds(tmp_path, stds)
    assert twin.model_std == stds
    rigs = perturbed_rigs(twin, perturbations=4, model_error=0.3, angle_noise=0.5)
    widths = {name: 0.3 + 3.0 * r for name, r in RELATIVE_STDS.items()}  # w_p = e + k sigma_p / |p|, k = 3
    corners = [(+1, +1, +1), (+1, +1, -1), (+1, -1, +1)]  # the first three of the box's eight, in order
    for rig, signs in zip(rigs[1:4], corners, strict=True):
        for name, sign in zip(("link_inertia", "stiffness", "mass"), signs, strict=True):
            ratio = getattr(rig.plant, name) / getattr(nominal, name)
            assert math.isclose(ratio, 1.0 + sign * widths[name], rel_tol=1e-12), (name, ratio)
        assert rig.plant.rotor_inertia == nominal.rotor_inertia
    # Wider than the model error alone on every axis, by the std of that axis.
    assert min(widths.values()) > 0.3 and len(set(widths.values())) == 3
    assert rigs[0] == twin.rig and rigs[4].delay_periods == twin.rig.delay_periods + 1
    # k = 0: the model error alone again.
    plain = perturbed_rigs(twin, perturbations=4, model_error=0.3, angle_noise=0.5, uncertainty_factor=0.0)
    assert plain == perturbed_rigs(load_scenario(RIG), perturbations=4, model_error=0.3, angle_noise=0.5)


def test_a_scenario_without_stds_is_perturbed_by_the_model_error_alone(tmp_path):
    scenario = load_scenario(RIG)
    assert scenario.model_std == {}
    nominal = scenario.controller.nominal
    rigs = perturbed_rigs(scenario, perturbations=9, model_error=0.3, angle_noise=0.5, uncertainty_factor=3.0)
    # The box's corners as they always were: +-0.3 on I, K and M, in itertools.product order.
    expected = [
        nominal.scaled(link_inertia=1.0 + a * 0.3, stiffness=1.0 + b * 0.3, mass=1.0 + c * 0.3)
        for a in (1, -1)
        for b in (1, -1)
        for c in (1, -1)
    ]
    assert [r.plant for r in rigs[1:9]] == expected
    # Zero stds in a twin's section are the same rigs as none at all.
    zeros = _with_stds(tmp_path, dict.fromkeys(RELATIVE_STDS, 0.0))
    assert perturbed_rigs(zeros, perturbations=9, model_error=0.3, angle_noise=0.5) == rigs


def test_the_stds_stay_under_a_params_file_and_bad_ones_are_refused(tmp_path):
    from fjr_control.commands.tune import overlay
    from fjr_control.core.errors import InvalidArgumentError, ScenarioError

    twin = _with_stds(tmp_path, {"stiffness": 0.05})
    extra = tmp_path / "gains.yaml"
    extra.write_text("fjr_controller:\n  ros__parameters:\n    lambda: 150.0\n")
    assert overlay(twin, extra).model_std == {"stiffness": 0.05}
    for section, match in (
        ({"stiffnes_std": 0.1}, "unknown key 'stiffnes_std'"),
        ({"stiffness": 0.1}, "unknown key 'stiffness'"),
        ({"stiffness_std": -0.1}, "finite number >= 0"),
        ({"stiffness_std": float("nan")}, "finite number >= 0"),
    ):
        document = yaml.safe_load(RIG.read_text()) | {"fjr_identify": {"ros__parameters": section}}
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump(document))
        with pytest.raises(ScenarioError, match=match) as info:
            load_scenario(path)
        assert "\n" not in str(info.value)
    # A std so large that a corner would have a stiffness <= 0.
    k = load_scenario(RIG).controller.nominal.stiffness
    with pytest.raises(InvalidArgumentError, match=r"stiffness.*below 1"):
        perturbed_rigs(_with_stds(tmp_path, {"stiffness": 0.25 * k}), perturbations=2, model_error=0.3, angle_noise=0.5)
