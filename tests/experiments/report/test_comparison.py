"""The comparison of two runs' verdict tables, group by group: where they differ."""

from tests.experiments.report.rows import edit, paper_like
from vpi_marl.experiments.report import comparison
from vpi_marl.experiments.report.comparison import Run
from vpi_marl.kinds import DEFAULT_LAYERS

KALMAN = {"type": "kalman", "sigma_a": 0.5}
NAMES = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}
#: The rows of one group at one d_front,0: two on the example, ten on the grid.
ROWS = 12


def _two_groups(rows):
    conditions = {c: {**DEFAULT_LAYERS, "vehicle": c} for c in ("vkc", "oac", "mpc")}
    conditions |= {
        n: {**DEFAULT_LAYERS, "vehicle": c, "predictor": KALMAN} for c, n in NAMES.items()
    }
    return {"conditions": conditions}, rows


def test_groups_are_matched_by_the_conditions_that_play_the_controllers():
    mine = Run("mine", *_two_groups(paper_like() + paper_like(names=NAMES)))
    rough = edit(paper_like(names=NAMES), lambda r: r["condition"] == "mpc-k", max_abs_accel=9.0)
    theirs = Run("theirs", *_two_groups(paper_like() + rough))
    text = "\n".join(comparison.section(mine, theirs))
    assert "### VKC = vkc, OAC = oac, MPC = mpc / VKC = vkc, OAC = oac, MPC = mpc" in text
    assert "### VKC = vkc-k, OAC = oac-k, MPC = mpc-k /" in text
    assert f"The verdicts agree on all {ROWS} rows." in text
    assert f"The verdicts differ on 1 of {ROWS} rows:" in text
    assert "| claim | scope | mine | theirs |" in text
    assert (
        "| 12. MPC smoother than OAC in every condition | 21.5 m | holds | does not hold |" in text
    )
    one = Run("one", {}, paper_like())  # a run of the plain group only
    text = "\n".join(comparison.section(mine, one))
    assert "- VKC = vkc-k, OAC = oac-k, MPC = mpc-k: no group of the same conditions in one" in text
    assert text.count("The verdicts agree") == 1


def test_runs_of_one_group_each_are_compared_whatever_the_names():
    mine = Run("mine", {}, paper_like())
    theirs = Run("theirs", {}, paper_like(names={"vkc": "VKC"}))
    text = "\n".join(comparison.section(mine, theirs))
    assert "### VKC = vkc, OAC = oac, MPC = mpc / VKC = VKC, OAC = oac, MPC = mpc" in text
    assert f"The verdicts agree on all {ROWS} rows." in text
    nothing = Run("nothing", {}, paper_like(controllers=("vkc",), names={"vkc": "zzz"}))
    assert "One of the runs has no condition playing" in "\n".join(
        comparison.section(mine, nothing)
    )


def test_a_d_front_one_run_lacks_is_a_difference():
    mine = Run("mine", {}, paper_like() + paper_like(d_front=16.5))
    theirs = Run("theirs", {}, paper_like())
    text = "\n".join(comparison.section(mine, theirs))
    assert (
        "| 3. the pedestrian yields when tau_gap exceeds the initial gap | 16.5 m | holds | - |"
        in (text)
    )
    assert "| all d_front,0 | holds | - |" in text


def test_each_run_simulates_the_example_with_its_own_preset():
    mine = Run("mine", {"preset": "reference"}, paper_like())
    theirs = Run("theirs", {"preset": "reference", "overrides": {"d_safe": 1.0}}, paper_like())
    text = "\n".join(comparison.section(mine, theirs))
    assert (
        "| 2. example: the vehicle is fully stopped while the pedestrian crosses | example "
        "| holds | does not hold |" in text
    )
