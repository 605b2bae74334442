"""Tests of the reproduction: the quick report is complete, and the numbers its sections compute
follow from the thesis's formulas."""

from __future__ import annotations

import importlib
import itertools
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reproduce import (
    chapter3,
    chapter4,
    chapter5,
    chapter7,
    inventory,
    phase_plane,
    piezo_calibration,
    piezo_steps,
    write_report,
)
from reproduce.report import Context, Run, delta, fmt, run, scenario, table
from simulation.analytic import kmp_for_n
from simulation.scenario import prepare

HEADINGS = [
    "(3.22): ZV shaper",
    "Figure 3.2:",
    "Figure 3.3:",
    "Figure 3.4:",
    "Figure 3.16:",
    "Figure 3.17:",
    "Figure 3.19:",
    "Figure 3.20:",
    "Eigenvalues of (4.39)",
    "Transfer function (4.41)",
    "Linearization of the nonlinear model (4.20)",
    "Table 4.1:",
    "Table 4.2:",
    "Table 4.3:",
    "Table 5.2",
    "Tables 5.3 and 5.4",
    "Table 7.2:",
    "Table 7.3:",
    "Table 7.4:",
    "Table 7.5:",
    "Table 7.7:",
    "Figures 7.19 and 7.20:",
    "Section 6.1 / Chapter 8: the hybrid XY stage",
    "Where the simulation and the thesis disagree",
    "Every table and figure of the thesis",
]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_report(tmp_path_factory.mktemp("report"), quick=True)


def test_report_has_every_section(report: Path) -> None:
    assert report.name == "report.md"
    headings = [line for line in report.read_text().splitlines() if line.startswith("#")]
    missing = [h for h in HEADINGS if not any(h in line for line in headings)]
    assert not missing


def test_report_figures_exist_and_are_pngs(report: Path) -> None:
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report.read_text())
    assert len(images) >= 15
    for name in images:
        data = (report.parent / name).read_bytes()
        assert name.endswith(".png") and data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name


def test_report_tables_are_rectangular(report: Path) -> None:
    def cells(line: str) -> int:
        return len(re.split(r"(?<!\\)\|", line.strip())) - 2

    lines = report.read_text().splitlines()
    tables = 0
    for i, line in enumerate(lines):
        if line.startswith("|---"):
            tables += 1
            width = cells(lines[i - 1])
            j = i + 1
            while j < len(lines) and lines[j].startswith("|"):
                assert cells(lines[j]) == width, lines[j]
                j += 1
    assert tables >= 30


def test_report_prints_the_computed_thesis_numbers(report: Path) -> None:
    text = report.read_text()
    for number in [
        "-886.6283",
        "-3.4359 + 100.4142j",
        "0.03129",
        "0.5268",
        "1.3117",
        "1.4182",
        "1.5248",
        "0.52356",
    ]:
        assert number in text, number
    assert "thesis" in text and "Unstable" in text


def test_zv_322() -> None:
    s = chapter3.zv_322()
    assert s.amplitudes[0] == pytest.approx(0.5236, abs=5e-5)
    assert s.amplitudes[1] == pytest.approx(0.4764, abs=5e-5)
    assert s.times[1] == pytest.approx(0.0314, abs=5e-5)


def test_balance_eigenvalues() -> None:
    p = chapter4.eigenvalues(7500.0)
    assert p[0] == pytest.approx(-886.6, abs=0.05)
    assert p[1].real == pytest.approx(-3.436, abs=5e-4) and p[2].real == pytest.approx(-3.436, abs=5e-4)
    assert sorted([p[1].imag, p[2].imag]) == pytest.approx([-100.41, 100.41], abs=5e-3)


def test_partial_fractions_rebuild_the_transfer_function() -> None:
    res, poles, direct = chapter4.partial_fractions()
    m = chapter4.reference_model()
    assert direct.size == 0 or np.allclose(direct, 0)
    for s in (0.0, 50j, 300.0 + 20j):
        exact = m.c @ np.linalg.solve(s * np.eye(3) - m.a, m.b)
        assert np.sum(res / (s - poles)) == pytest.approx(exact, rel=1e-9)
    assert np.sum(res / (0 - poles)).real == pytest.approx(m.dc_gain, rel=1e-9)


def test_table_4_2() -> None:
    s = chapter4.table_4_2()
    assert s.amplitudes[0] == pytest.approx(0.5268, abs=5e-5)
    assert s.times[1] == pytest.approx(0.03129, abs=5e-6)


def test_table_4_1_amplitudes(tmp_path: Path) -> None:
    rows = chapter4.table_4_1(Context(tmp_path, quick=True))
    assert [round(r.a1_prime * 1e3, 4) for r in rows] == [1.3117, 1.4182, 1.5248]
    assert [round(r.a2_prime * 1e3, 4) for r in rows] == [0.1883, 0.2318, 0.2752]
    for r in rows:
        assert r.t2 == pytest.approx(r.step.peak_time - 0.008)
        assert 0.03 < r.step.peak_time < 0.08 and 0.2 < r.step.overshoot < 0.8


def test_table_4_3_faster_model_settles_sooner() -> None:
    times = [chapter4.table_4_3(k)[1] or math.inf for k in chapter4.K_TABLE_43]
    assert all(b < a < math.inf for a, b in itertools.pairwise(times))
    assert chapter4.table_4_3(7500.0)[0].times[1] == pytest.approx(0.03129, abs=5e-6)


def test_tables_5_3_5_4() -> None:
    s1, s3 = chapter5.single_mode_shapers()
    assert s1.amplitudes[0] == pytest.approx(0.5627, abs=5e-5)
    assert s1.times[1] == pytest.approx(9.17e-4, abs=5e-7)
    assert s3.amplitudes[0] == pytest.approx(0.5036, abs=5e-5)
    two = chapter5.two_mode_shaper()
    assert two.amplitudes == pytest.approx([0.2834, 0.2793, 0.2202, 0.2171], abs=5e-5)
    assert two.amplitudes.sum() == pytest.approx(1.0)


def test_pi_grid_cells() -> None:
    stable, unstable = chapter5.pi_cell(0.3, 333.0), chapter5.pi_cell(0.3, 1000.0)
    assert stable.stable and stable.sim.stable and stable.rmse is not None and 0.01 < stable.rmse < 0.5
    assert not unstable.stable and unstable.label == "Unstable"


def test_formatting_helpers() -> None:
    assert fmt(None) == "—" and fmt(float("nan")) == "—"
    assert fmt(-0.00001, ".4f") == "0.0000"
    assert delta(1.0, None) == "—" and delta(1.5, 1.0, "+.1f") == "+0.5"
    assert table(["a", "|b|"], [[1, "x | y"]]).splitlines()[2] == "| 1 | x \\| y |"


def test_reproduce_without_matplotlib_exits_2_naming_the_extra(tmp_path: Path) -> None:
    blocked = (
        "import sys; sys.modules['matplotlib'] = None; "
        "from backend.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", blocked, "reproduce", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert "stagelab[report]" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "report.md").exists()


def test_figure_3_17_l2_rises_between_5_75_and_8() -> None:
    # the closed form (3.48)-(3.51) over 2 s at F_c = 1.5: the thesis's "decreases monotonically" is false
    low, high = chapter3.l2_closed_form(5.75, 2.0), chapter3.l2_closed_form(8.0, 2.0)
    assert low == pytest.approx(31.16e-6, rel=2e-3) and high == pytest.approx(39.19e-6, rel=2e-3)
    assert chapter3.l2_closed_form(100.0, 2.0) < low


def test_rises_finds_each_stretch_of_increase() -> None:
    ks = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    values = [9.0, 8.0, 8.5, 8.7, 3.0, 4.0, 2.0]
    assert chapter3.rises(ks, values) == [(2.0, 8.0, 4.0, 8.7), (5.0, 3.0, 6.0, 4.0)]
    assert chapter3.rises(ks, sorted(values, reverse=True)) == []
    assert 5.75 in chapter3.dense_gains(quick=True) and 8.0 in chapter3.dense_gains(quick=True)


def test_4_41_constant_is_a_misprint_of_9966() -> None:
    assert chapter4.partial_fractions_constant() == pytest.approx(9966.2, abs=0.05)
    assert chapter4.dc_gain_441() == pytest.approx(0.0226, abs=5e-4)  # as printed, 99.66
    assert chapter4.dc_gain_441(9966.2) == pytest.approx(1.0, abs=5e-4)


def test_sampled_divergence_has_no_number() -> None:
    cell = chapter5.pi_cell(5.0, 1000.0)
    assert cell.stable and cell.sampled_diverges
    assert cell.rmse is None and cell.label.startswith("unstable (sampled)")


def test_report_flags_its_own_claims(report: Path) -> None:
    text = report.read_text()
    assert "unstable (sampled)" in text and "348.73" not in text
    assert "withheld in this copy" not in text
    assert "**Misprint**" in text and "9966.2" in text
    assert "does **not** decrease monotonically" in text and "as the thesis states.\n" not in text


def _vmrzvb(params: dict[str, object], controller: str = "vmrzvb") -> Run:
    spec = scenario(
        "dual_solenoid",
        controller,
        0.3e-3,
        0.6,
        plant_params={"coulomb": 0.72},
        controller_params=params,
        initial=-0.65e-3,
        rate=500.0,
        band=0.02,
    )
    return run(spec)


def test_vmrzvb_loop_gain_reading() -> None:
    spec = scenario("dual_solenoid", "vmrzvb", 0.3e-3, 0.01, controller_params={"k_m": 9000.0})
    assert prepare(spec).design.cp[1] == 7500.0  # default: the loop keeps its K
    spec["controller"]["params"]["loop_gain"] = "k_m"
    assert prepare(spec).design.cp[1] == 9000.0
    # Table 7.5 at 500 Hz: only with the loop at K does VMRZVB overshoot a few % and beat ZVB (K = 9000)
    own = _vmrzvb({"k_m": 9000.0, "k_mp": 0.2})
    both = _vmrzvb({"k_m": 9000.0, "k_mp": 0.2, "loop_gain": "k_m"})
    zvb = _vmrzvb({"k": 9000.0}, "zvb")
    assert own.metrics and both.metrics and zvb.metrics
    assert own.metrics.overshoot_percent > 10.0 and both.metrics.overshoot_percent < 5.0
    assert both.metrics.settling_time and zvb.metrics.settling_time and own.metrics.settling_time
    assert both.metrics.settling_time < zvb.metrics.settling_time < own.metrics.settling_time


def test_friction_per_experiment() -> None:
    # Section 7.1.1: F_c = 1.3 from the on-off runs (Table 7.2); 7.1.3: 0.72 from the balance runs
    assert chapter7.repeat_friction("7.2") == pytest.approx([1.17, 1.3, 1.43])
    for number in ("7.3", "7.4", "7.5"):
        assert chapter7.repeat_friction(number) == pytest.approx([0.648, 0.72, 0.792])


def test_report_has_the_ordering_summary_line(report: Path) -> None:
    text = report.read_text()
    found = re.search(
        r"\*\*Ordering summary \(uncalibrated, all tables\):\*\* (\d+) of (\d+) pairwise orderings", text
    )
    assert found and 0 <= int(found[1]) <= int(found[2])
    # 7.2: 2 controllers, 7.3: 3, 7.4, 7.5: 2 each -> 1 + 3 + 1 + 1 pairs x 4 metrics; 7.7: 3 pairs x 5 x 3
    assert int(found[2]) == 6 * 4 + 3 * 5 * 3
    assert "Controller rankings with a margin" in text


def test_calibration_targets_are_the_thesis_printed_values(tmp_path: Path) -> None:
    from reproduce.calibration import FLOORS, table_targets

    row = chapter4.table_4_1(Context(tmp_path, quick=True))[-1]
    tables = {t.number: t for t in chapter7.solenoid_tables({500.0: row, 10_000.0: row})}
    balance = table_targets(tables["7.3"])[0]
    assert balance.label == "Balance" and balance.means["settling"] == 0.5067
    assert balance.means["overshoot"] == pytest.approx((99.71 + 89.99 + 89.85) / 3)
    assert balance.scales["steady"] == pytest.approx(0.0316, abs=5e-5)  # (7.4) of -0.084, -0.149, -0.153
    on_off = table_targets(tables["7.2"])[0]
    assert on_off.means["steady"] == pytest.approx(1.8 - 1.795)  # Table 7.2 prints x', not r - x'
    assert all(v >= FLOORS[k] for t in table_targets(tables["7.4"]) for k, v in t.scales.items())


def test_report_calibrated_fit_and_prediction(report: Path) -> None:
    text = report.read_text()
    assert "### Calibrated solenoid stage: fit on Tables 7.2/7.3, prediction of Tables 7.4/7.5" in text
    assert re.search(r"RMS \d+\.\d+ on the fitted tables, \d+\.\d+ on the predicted ones", text)
    found = re.search(
        r"\*\*Ordering summary \(calibrated solenoid, 500 Hz\):\*\* fitted Tables 7.2, 7.3: (\d+) of (\d+) "
        r"pairwise orderings .*?predicted Tables 7.4, 7.5: (\d+) of (\d+)",
        text,
    )
    assert found and int(found[2]) == (1 + 3) * 4 and int(found[4]) == (1 + 1) * 4


def test_calibrate_command_prints_the_fit(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from reproduce import calibrate

    assert calibrate.main(["--quick"]) == 0
    fitted = json.loads(capsys.readouterr().out)
    assert set(fitted) == {"on-off", "balance"}
    for family in fitted.values():
        assert 0.0 < family["coulomb"] <= family["static"] and family["evaluations"] >= 8


THESIS_FIGURES = {1: 2, 2: 2, 3: 20, 4: 10, 5: 4, 6: 8, 7: 20}
"""Figures per chapter of the thesis."""
THESIS_TABLES = {4: 3, 5: 4, 6: 1, 7: 7}


def test_the_inventory_lists_every_table_and_figure_of_the_thesis_once() -> None:
    numbers = [item.number for item in inventory.ITEMS]
    expected = [f"Figure {c}.{n}" for c, count in THESIS_FIGURES.items() for n in range(1, count + 1)]
    expected += [f"Table {c}.{n}" for c, count in THESIS_TABLES.items() for n in range(1, count + 1)]
    assert len(numbers) == len(set(numbers))
    assert sorted(numbers) == sorted(expected)
    assert all(item.status in inventory.STATUSES and item.where for item in inventory.ITEMS)


def test_the_inventory_points_at_real_sections_and_modules(report: Path) -> None:
    headings = [line.lstrip("#").strip() for line in report.read_text().splitlines() if line.startswith("#")]
    for item in inventory.ITEMS:
        if item.status in ("reproduced", "compared"):
            assert any(h.startswith(item.where) for h in headings), item
        elif item.status == "implemented":
            importlib.import_module(item.where)
    assert f"{len(inventory.ITEMS)} tables and figures: " in report.read_text()


def test_the_single_mode_shaper_leaves_the_second_mode_ringing() -> None:
    """Section 7.2 on Figures 7.12/7.13, in the model; and Figure 7.11's PI diverges on (5.4)."""
    pi, zv1, zvp = (piezo_steps.shaped_step(*case) for case in piezo_steps.CASES)
    assert not pi.run.stable and min(m.zeta for m in pi.modes) < 0
    assert zv1.residual_pp is not None and zvp.residual_pp is not None and zv1.residual_hz is not None
    assert zv1.residual_pp > 20 * zvp.residual_pp
    second = max(m.omega_n for m in zv1.modes) / (2 * math.pi)
    assert abs(zv1.residual_hz - second) <= 1 / piezo_steps.WINDOW


def test_theorem_3_2_error_stays_on_the_circle_through_the_origin() -> None:
    """On (3.52)'s gains max |e_y| = F_c / (2 n^2 omega_m^2), below the thesis's (3.61); off them, more."""
    for n in (2, 3):
        o = phase_plane.orbit(kmp_for_n(n, 0.0))
        assert o.n == pytest.approx(n)
        assert o.peak == pytest.approx(phase_plane.tight_bound(n), rel=0.01)
        assert o.peak < phase_plane.thesis_bound(n)
    off = phase_plane.orbit(phase_plane.OFF_GAIN)
    assert off.peak > 3 * phase_plane.tight_bound(off.n)


def test_the_piezo_pi_gains_scale_fitted_on_table_7_6_predicts_table_7_7(tmp_path: Path) -> None:
    """One factor on the PI gains, fitted on 9 cells of Table 7.6, makes K_i = 1000 stable as measured and
    predicts Table 7.7's 1 µm PI RMSE (0.1645 µm, not fitted) within 15 %."""
    pi = piezo_calibration.fit(Context(tmp_path, quick=True))
    assert 0.04 < pi.g < 0.07 and pi.cost < 0.1
    assert pi.nominal[0.3, 1000.0] is None and pi.cells[0.3, 1000.0] is not None
    predicted, _ = piezo_calibration.rmse(*piezo_calibration.PI_77, pi.g)
    assert predicted == pytest.approx(chapter7.THESIS_77[1.0, "PI"][0], rel=0.15)
