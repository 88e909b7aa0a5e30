"""Actuator diagnostics and the robustness study (issue 10, sections 5 and 7)."""

import json

import numpy as np
import pytest

import dmdctrl as dc
from dmdctrl import robustness


def _plate():
    return dc.HeatPlant2D(grid_shape=21, length=12.0, alpha=1.0,
                          heater_positions=[[6, 6], [6, 14], [14, 6], [14, 14]],
                          window=((3, 18), (3, 18)))


@pytest.fixture(scope="module")
def plate_model():
    plant = _plate()
    u = dc.random_steps(q=4, steps=600, hold=30, seed=0)
    images = plant.observe(plant.simulate(u))
    model = dc.fit_dmdc(images[:401], u[:, :400], r=10, s=14)
    reference = dc.gaussian_field(shape=plant.image_shape, decay=2e-2, peak=0.6)
    return plant, model, reference


def test_half_gain_heater_is_flagged_exactly(plate_model):
    plant, model, reference = plate_model
    mpc = dc.MPC(model, horizon=5, disturbance="input")
    mpc.set_target(reference)
    result = dc.closed_loop(plant, mpc, steps=40, input_gain=[1, 0.5, 1, 1])
    assert result.input_disturbance.shape == (4, 40)
    report = dc.flag_actuators(result.input_disturbance, result.inputs)
    assert report.flagged == (1,)
    # The plate received 0.5 u on heater 1: the estimate recovers the gain.
    assert report.relative_effect[1] == pytest.approx(0.5, abs=0.02)
    np.testing.assert_allclose(np.delete(report.relative_effect, 1), 1.0,
                               atol=0.02)


def test_healthy_heaters_are_not_flagged(plate_model):
    plant, model, reference = plate_model
    mpc = dc.MPC(model, horizon=5, disturbance="input")
    mpc.set_target(reference)
    result = dc.closed_loop(plant, mpc, steps=40)
    assert dc.flag_actuators(result.input_disturbance, result.inputs).flagged == ()


def test_no_input_disturbance_without_an_input_estimator(plate_model):
    plant, model, reference = plate_model
    for mpc in (dc.MPC(model, horizon=5), dc.MPC(model, horizon=5,
                                                 disturbance="output")):
        mpc.set_target(reference)
        assert dc.closed_loop(plant, mpc, steps=2).input_disturbance is None


def test_flag_actuators_formula_and_idle_heaters():
    d = np.array([[0.0, 0.0], [-1.0, -3.0], [5.0, 5.0]])
    u = np.array([[2.0, 2.0], [2.0, 4.0], [0.0, 0.0]])
    report = dc.flag_actuators(d, u, threshold=0.2, window=2)
    # (u + d) / u of the means over the window: (3 - 2) / 3.
    np.testing.assert_allclose(report.relative_effect[:2], [1.0, 1.0 / 3.0])
    assert np.isnan(report.relative_effect[2])   # idle: not judged
    assert report.flagged == (1,)


@pytest.mark.parametrize("kwargs, name", [
    (dict(input_disturbance=[[np.nan]], inputs=[[1.0]]), "input_disturbance"),
    (dict(input_disturbance=[1.0, 2.0], inputs=[1.0]), "same shape"),
    (dict(input_disturbance=[1.0], inputs=[1.0], threshold=-1), "threshold"),
    (dict(input_disturbance=[1.0], inputs=[1.0], window=0), "window"),
])
def test_flag_actuators_rejects_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        dc.flag_actuators(**kwargs)


def _small_config(**changes):
    options = dict(plant=_plate(), steps=25, scenarios=robustness.SCENARIOS,
                   identification_steps=600, training_steps=400, hold=30,
                   r=10, s=14, horizon=5, reference_decay=2e-2,
                   reference_peak=0.6, heat_load=0.05)
    options.update(changes)
    return dc.RobustnessConfig.quick(**options)


@pytest.fixture(scope="module")
def small_study():
    return dc.run_robustness_study(_small_config())


def test_study_rows_and_true_plant_limits(small_study):
    rows = {(row["scenario"], row["controller"]): row for row in small_study.rows}
    assert len(rows) == 2 * len(robustness.SCENARIOS)
    config = small_study.config
    reference = dc.gaussian_field(shape=config.plant.image_shape, decay=2e-2,
                                  peak=0.6)
    # The gain scenario's limit is the plate's with 0.8 G: the same as the
    # limit of G with u_max = 8 (independent computation from the gain).
    gain = 0.8 * config.plant.steady_state_gain()
    expected = dc.steady_state_limit(gain, reference, 0.0, 10.0, 0.0, 1.0).error
    assert rows["gain 0.8", "paper MPC"]["limit"] == pytest.approx(expected, rel=1e-6)
    # The heat load moves the limit (the true plant's source is included).
    assert rows["heat load", "paper MPC"]["limit"] != pytest.approx(
        rows["nominal", "paper MPC"]["limit"], rel=1e-3)
    for row in rows.values():
        assert row["ratio"] == pytest.approx(row["final_error"] / row["limit"])
        assert row["max_violation"] >= 0 and row["worst_ms"] >= row["median_ms"]


def test_offset_free_beats_the_paper_mpc_under_mismatch(small_study):
    rows = {(row["scenario"], row["controller"]): row for row in small_study.rows}
    for scenario in ("gain 0.8", "heat load"):
        paper = rows[scenario, "paper MPC"]["ratio"]
        offset_free = rows[scenario, "offset-free + tightened"]["ratio"]
        assert abs(offset_free - 1) < abs(paper - 1)
    # Dead pixels: the estimator uses the valid pixels and never fails.
    assert rows["dead pixels", "offset-free + tightened"]["failed_steps"] == 0


def test_study_outputs(small_study):
    table = small_study.format_table()
    assert table.count("\n") == 1 + len(small_study.rows)
    data = json.loads(small_study.to_json())
    assert data["rows"] == json.loads(json.dumps(list(small_study.rows)))
    assert len(data["errors"]["nominal / paper MPC"]) == 26
    figure, axes = dc.plot_robustness(small_study)
    assert figure.__class__.__name__ == "Figure" and len(axes[0].patches) == 12


def test_config_checks():
    with pytest.raises(ValueError, match="scenarios"):
        dc.RobustnessConfig(scenarios=("windy",))
    with pytest.raises(ValueError, match="training_steps"):
        dc.RobustnessConfig(training_steps=5000)
    with pytest.raises(ValueError, match="disturbance"):
        dc.RobustnessConfig(disturbance="state")
    with pytest.raises(TypeError, match="config"):
        dc.run_robustness_study(config="quick")


def test_cli_robustness_writes_table_figure_and_json(tmp_path, monkeypatch, capsys):
    from dmdctrl import cli

    small = _small_config(steps=5, scenarios=("nominal",))
    monkeypatch.setattr(robustness.RobustnessConfig, "quick",
                        classmethod(lambda cls, **changes: small))
    assert cli.main(["robustness", "--quick", "--out", str(tmp_path),
                     "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| nominal | paper MPC |" in printed
    assert (tmp_path / "robustness.png").stat().st_size > 0
    data = json.loads((tmp_path / "robustness.json").read_text())
    assert [row["controller"] for row in data["rows"]] == list(robustness.CONTROLLERS)


def test_result_actuator_report_matches_flag_actuators(plate_model):
    plant, model, reference = plate_model
    mpc = dc.MPC(model, horizon=5, disturbance="input")
    mpc.set_target(reference)
    result = dc.closed_loop(plant, mpc, steps=30, input_gain=[1, 1, 1, 0.0])
    report = result.actuator_report(threshold=0.3)
    direct = dc.flag_actuators(result.input_disturbance, result.inputs, 0.3)
    np.testing.assert_array_equal(report.relative_effect, direct.relative_effect)
    assert report.flagged == (3,)      # a failed heater: effect ~0
    paper = dc.MPC(model, horizon=5)
    paper.set_target(reference)
    with pytest.raises(ValueError, match="input_disturbance"):
        dc.closed_loop(plant, paper, steps=1).actuator_report()


def test_output_disturbance_study_follows_the_heat_load():
    config = _small_config(scenarios=("heat load",), disturbance="output")
    rows = {row["controller"]: row for row in
            dc.run_robustness_study(config).rows}
    assert (abs(rows["offset-free + tightened"]["ratio"] - 1)
            < abs(rows["paper MPC"]["ratio"] - 1))


def test_issue_scenarios_are_true_plants_with_their_own_limits():
    # The new scenarios change the plate itself (its constructor arguments),
    # so their limits are those plates' limits, computed here independently.
    plant = _plate()
    config = _small_config()
    reference = dc.gaussian_field(shape=plant.image_shape, decay=2e-2, peak=0.6)
    for name, expected in (("alpha 7.0", dict(alpha=7.0)),
                           ("ambient -0.1", dict(boundary=-0.1)),
                           ("ambient +0.1", dict(boundary=0.1))):
        true_plant, keywords, gain = robustness._scenario(name, plant, config)
        assert keywords == {} and gain == 1.0
        twin = dc.HeatPlant2D(grid_shape=21, length=12.0,
                              heater_positions=plant.heater_positions,
                              window=((3, 18), (3, 18)),
                              **{"alpha": 1.0, **expected})
        mine = dc.steady_state_limit(true_plant, reference, 0.0, 10.0, 0.0, 1.0)
        theirs = dc.steady_state_limit(twin, reference, 0.0, 10.0, 0.0, 1.0)
        assert mine.error == pytest.approx(theirs.error, rel=1e-9)
    assert robustness._scenario("gain 1.2", plant, config)[1:] == (
        {"input_gain": 1.2}, 1.2)
    assert set(robustness.SCENARIOS) < set(robustness.ALL_SCENARIOS)
    assert len(robustness.ALL_SCENARIOS) == 11


def test_combined_study_on_the_new_scenarios():
    config = _small_config(scenarios=("gain 1.2", "ambient +0.1"),
                           disturbance="combined")
    rows = {(row["scenario"], row["controller"]): row
            for row in dc.run_robustness_study(config).rows}
    for scenario in ("gain 1.2", "ambient +0.1"):
        paper = rows[scenario, "paper MPC"]["ratio"]
        offset_free = rows[scenario, "offset-free + tightened"]["ratio"]
        assert abs(offset_free - 1) < abs(paper - 1)
    with pytest.raises(ValueError, match="disturbance must be one of"):
        dc.RobustnessConfig(disturbance=None)


def test_cli_robustness_refuses_an_unknown_disturbance_model(tmp_path, capsys):
    from dmdctrl import cli

    with pytest.raises(SystemExit):
        cli.main(["robustness", "--quick", "--all", "--disturbance", "state",
                  "--out", str(tmp_path)])
    assert "disturbance must be one of" in capsys.readouterr().err


def test_missed_targets_reads_each_threshold(small_study):
    rows = [dict(row) for row in small_study.rows]
    offset_free = [row for row in rows if row["controller"] == robustness.CONTROLLERS[1]]
    for row in offset_free:
        row.update(ratio=1.0, max_violation=0.0, median_ms=1.0, worst_ms=2.0)
    nominal, noisy = offset_free[0], next(r for r in offset_free
                                          if r["scenario"] == "noise 0.03")
    result = dc.RobustnessResult(None, tuple(rows), {}, {})
    assert result.missed_targets() == []
    nominal.update(ratio=1.02, max_violation=1e-4, worst_ms=150.0)
    noisy.update(max_violation=1e-3, median_ms=12.0)
    assert result.missed_targets() == [
        "nominal: ratio 1.0200 > 1.01", "nominal: violation 0.0001 > 0 (noise-free)",
        "nominal: worst step 150.0 ms > 100.0 ms",
        "noise 0.03: median step 12.0 ms > 10.0 ms"]
    # The paper's MPC is judged only when asked for.
    paper = next(r for r in rows if r["controller"] == robustness.CONTROLLERS[0]
                 and r["scenario"] == "heat load")
    paper.update(ratio=2.0, max_violation=0.0, median_ms=1.0, worst_ms=2.0)
    assert len(result.missed_targets()) == 4
    assert "heat load: ratio 2.0000 > 1.01" in result.missed_targets(
        controller=robustness.CONTROLLERS[0])


@pytest.mark.slow
def test_uncertainty_backoff_removes_the_first_approach_overshoot_at_alpha_7():
    # The reference plate (the study's model), conductivity 7.0 against the
    # fitted 5.95, no noise: the 'combined' loop overshoots y_max during its
    # first approach (steps 12-28 of 100, 0.0018) unless its bounds back
    # off by the filter's own uncertainty.  30 steps hold the approach.
    from dmdctrl.closedloop import closed_loop

    config = robustness.RobustnessConfig(scenarios=("alpha 7.0",), steps=30)
    plant = dc.HeatPlant2D()
    model, margins = robustness._identify(plant, config)
    true_plant, keywords, _ = robustness._scenario("alpha 7.0", plant, config)
    reference = dc.gaussian_field(shape=plant.image_shape)
    overshoot = {}
    for backoff in (None, robustness.UNCERTAINTY_BACKOFF):
        build = robustness._controllers(model, margins, 0.0, "combined",
                                        config.residual_accuracy,
                                        backoff)[robustness.CONTROLLERS[1]]
        mpc = build(config.horizon)
        mpc.set_target(reference)
        result = closed_loop(true_plant, mpc, steps=config.steps, **keywords)
        overshoot[backoff] = float((result.images - 1.0).max())
    assert overshoot[None] > 1e-3
    assert overshoot[robustness.UNCERTAINTY_BACKOFF] <= 1e-9


@pytest.mark.parametrize("value, message", [
    ("-1", "uncertainty_backoff must be None or a non-negative"),
    ("lots", "--uncertainty-backoff must be a non-negative number"),
])
def test_cli_robustness_refuses_a_bad_uncertainty_backoff(tmp_path, capsys,
                                                          value, message):
    from dmdctrl import cli

    with pytest.raises(SystemExit):
        cli.main(["robustness", "--quick", "--uncertainty-backoff", value,
                  "--out", str(tmp_path)])
    assert message in capsys.readouterr().err


def test_cli_robustness_passes_the_uncertainty_backoff(tmp_path, monkeypatch):
    from dmdctrl import cli

    class Stop(Exception):
        pass

    seen = []

    def stop(config, progress):
        seen.append(config.uncertainty_backoff)
        raise Stop

    monkeypatch.setattr(robustness, "run_robustness_study", stop)
    for value in ("none", "1.5"):
        with pytest.raises(Stop):
            cli.main(["robustness", "--quick", "--uncertainty-backoff", value,
                      "--out", str(tmp_path)])
    assert seen == [None, 1.5]
