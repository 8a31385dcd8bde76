"""report.md: every section, assembled."""

import re

from tests.experiments.report.rows import edit, failed, paper_like
from vpi_marl.experiments.config import ExperimentConfig
from vpi_marl.experiments.report import write_report
from vpi_marl.experiments.report.comparison import Run
from vpi_marl.kinds import DEFAULT_LAYERS

SECTIONS = [
    "## Configuration",
    "## Totals",
    "## Per condition",
    "## Per condition, whole grid",
    "## The paper's findings",
    "## Layer metrics",
    "## Figures",
]


def _table_widths(text):
    widths = set()
    for line in text.splitlines():
        if line.startswith("|"):
            widths.add(len(re.findall(r"(?<!\\)\|", line)))
    return widths


def _grid_verdicts(text):
    """The verdict table's rows at one d_front,0: claim number -> verdict."""
    found = re.findall(r"^\| (\d+)\. [^|]+ \| ([a-z* ]+) \|$", text, flags=re.MULTILINE)
    return {int(number): verdict for number, verdict in found}


def _headings(text):
    return [line for line in text.splitlines() if line.startswith("## ")]


def test_report_has_every_section_in_order(tmp_path):
    figures_dir = tmp_path / "figures"
    figures_dir.mkdir()
    figure = figures_dir / "quantitative_dfront_21.5.png"
    figure.write_bytes(b"\x89PNG\r\n\x1a\n")
    rows = [*paper_like(), failed("oac", 21.5, 4.0, 12)]
    config = ExperimentConfig(episodes=4).resolved().as_dict()
    config["wall_time_s"] = 12.5
    path = write_report(rows, config, tmp_path, [figure], figure_errors=["mpc: RuntimeError: x"])
    assert path == tmp_path / "report.md"
    text = path.read_text()
    assert _headings(text) == SECTIONS
    assert '| `preset` | "paper" |' in text
    assert "`conditions`" not in text  # shown as the table of layers instead
    assert "### Conditions" in text
    assert (
        "| VKC | time_gap | social_force | point_mass | constant_velocity | vkc | longitudinal "
        "| paper_crossing |" in text
    )
    assert "Episodes stored: 145 (144 completed, 1 failed)" in text
    assert "RuntimeError: plugin exploded" in text
    assert "Wall time: 12.5 s" in text
    assert "| 21.5 | 10 | VKC | 12 | 0 | 25% | 50% | 25% |" in text
    assert "| 21.5 | 4 | OAC | 13 | 1 | 0% |" in text
    assert "0 cannot tell (of 12 rows)" in text  # the example simulated with paper
    assert _grid_verdicts(text) == dict.fromkeys(range(3, 13), "holds")
    assert "Played by" not in text and "### Group" not in text  # one group: as the paper
    assert "[quantitative_dfront_21.5.png](figures/quantitative_dfront_21.5.png)" in text
    assert "qualitative_paper_mpc_evolution.png (not generated)" in text
    assert "![quantitative_dfront_21.5](figures/quantitative_dfront_21.5.png)" in text
    assert "### Figures that could not be drawn\n\n- mpc: RuntimeError: x" in text
    assert not re.search(r"<[a-zA-Z/!]", text)  # markdown only, no HTML
    # settings, the example's rows and each claim's, the verdict table, layers, whole grid,
    # per cell
    assert _table_widths(text) == {3, 5, 9, 19}
    assert re.search(r"^\| VKC \| \d+ \| \d+% \|", text, flags=re.MULTILINE)


def test_report_marks_the_rows_that_do_not_hold_and_cannot_tell(tmp_path):
    rows = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.5)
    rows = [r for r in rows if r["condition"] != "vkc"]
    text = write_report(rows, {}, tmp_path, []).read_text()
    assert "| 12. MPC smoother than OAC in every condition | **does not hold** |" in text
    assert "| 6. OAC safest when the pedestrian does not yield | cannot tell |" in text
    assert "| 21.5 m | - | cannot tell | no episodes of VKC |" in text
    assert "the store's configuration names no preset to simulate the example with" in text
    assert "No configuration was recorded." in text
    assert "### Conditions" not in text
    assert "quantitative_dfront_21.5.png (not generated)" in text
    assert "Wall time" not in text


def test_a_010_configuration_shows_its_conditions_layers(tmp_path):
    config = {"version": "0.1.0", "preset": "paper", "controllers": ["vkc", "oac", "mpc"],
              "predictor": "kalman"}  # fmt: skip
    text = write_report(paper_like(), config, tmp_path, []).read_text()
    assert "Written by vpi_marl 0.1.0" in text
    assert "| MPC | time_gap | social_force | point_mass | kalman | mpc | longitudinal |" in text
    assert "0 cannot tell (of 12 rows)" in text
    assert _grid_verdicts(text) == dict.fromkeys(range(3, 13), "holds")


def test_a_run_of_two_groups_checks_the_findings_in_each(tmp_path):
    names = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}
    kalman = {"type": "kalman", "sigma_a": 0.5}
    config = {
        "preset": "paper",
        "conditions": {
            **{c: {**DEFAULT_LAYERS, "vehicle": c} for c in ("vkc", "oac", "mpc")},
            **{n: {**DEFAULT_LAYERS, "vehicle": c, "predictor": kalman} for c, n in names.items()},
            "other": {**DEFAULT_LAYERS, "vehicle": "zzz"},
        },
    }
    rows = (
        paper_like()
        + paper_like(names=names)
        + paper_like(controllers=("vkc",), names={"vkc": "other"})
    )
    text = write_report(rows, config, tmp_path, []).read_text()
    assert "The conditions form 2 groups" in text
    assert "### Group 1: VKC = vkc, OAC = oac, MPC = mpc (predictor constant_velocity)" in text
    assert (
        "### Group 2: VKC = vkc-k, OAC = oac-k, MPC = mpc-k (predictor kalman(sigma_a=0.5))" in text
    )
    assert "Not in any group checked: other (no vehicle layer" in text
    assert text.count("0 cannot tell (of 12 rows)") == 2
    assert "#### 4. Equal minimum distance when the pedestrian yields" in text


def test_a_run_without_the_papers_controllers_checks_no_findings(tmp_path):
    rows = paper_like(controllers=("vkc",), names={"vkc": "zzz"})
    text = write_report(rows, {"conditions": {"zzz": {"vehicle": "zzz"}}}, tmp_path, []).read_text()
    assert "No condition plays VKC, OAC or MPC" in text


def test_renamed_conditions_say_who_plays_the_controllers(tmp_path):
    names = {"vkc": "a", "oac": "b", "mpc": "c"}
    config = {"conditions": {n: {**DEFAULT_LAYERS, "vehicle": c} for c, n in names.items()}}
    text = write_report(paper_like(names=names), config, tmp_path, []).read_text()
    assert "Played by: VKC = a, OAC = b, MPC = c." in text
    assert "10 hold, 0 do not hold, 2 cannot tell (of 12 rows)" in text  # no preset


def test_the_comparison_lists_the_rows_where_the_runs_differ(tmp_path):
    rough = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.5)
    other = Run("OTHER (reference)", {"preset": "reference"}, rough)
    text = write_report(paper_like(), {"preset": "paper"}, tmp_path, [], compare=other).read_text()
    assert _headings(text)[-1] == "## Compared with OTHER (reference)"
    assert "| claim | scope | this run (paper) | OTHER (reference) |" in text
    smoother = "| 12. MPC smoother than OAC in every condition | 21.5 m |"
    assert f"{smoother} holds | does not hold |" in text
