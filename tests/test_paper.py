import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.paper import eq9_as_printed, run_paper, table2
from ucr3core.paper_tables import PAPER_TABLE2


def test_table2_columns_that_reproduce():
    t = table2()
    for col in ("r2", "r3", "x_E"):  # printed with 3 decimals
        np.testing.assert_allclose(t[f"{col} computed"], t[f"{col} printed"], atol=6e-4, err_msg=col)
    # the printed y_E is eq. (9) as printed, not the constraint
    np.testing.assert_allclose(t["y_E printed"], eq9_as_printed(PAPER_TABLE2[:, 7], PAPER_TABLE2[:, 8]), atol=2e-3)
    assert np.max(np.abs(t["y_E computed"] - t["y_E printed"])) > 10
    np.testing.assert_array_equal(t["home-branch FK recovers pose"], [False, True, True, True, True, True])


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    """``(folder, result)`` of one reproduction (128 poses, seed 3), shared by the tests below."""
    folder = tmp_path_factory.mktemp("paper") / "a"
    return folder, run_paper(folder, n_poses=128, seed=3)


def test_ucr3_paper_writes_the_reproduction_and_the_same_seed_gives_the_same_files(reproduction, tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path), "--n-poses", "128", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "[holds] The drive limbs" in out
    doc = (tmp_path / "paper-reproduction.md").read_text()
    assert "## 2. Table 2 recomputed" in doc and "figures/fig3_sensitivity.png" in doc
    for name in ("table2.csv", "fig3_sensitivity.csv", "fig3_sensitivity.png", "fig4_sensitivity_vs_eta.csv", "fig4_sensitivity_vs_eta.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 100, name
    fig3 = pd.read_csv(tmp_path / "figures" / "fig3_sensitivity.csv", index_col=0)
    np.testing.assert_allclose(fig3.sum(), 1.0, atol=1e-9)
    fig4 = pd.read_csv(tmp_path / "figures" / "fig4_sensitivity_vs_eta.csv", index_col=0)
    assert len(fig4) >= 5 and (fig4["workspace volume"] > 0).all()
    assert not list(tmp_path.rglob("*.tmp"))  # atomic writes leave no temporaries
    earlier, _ = reproduction  # the same seed, computed again through the command: the same bytes
    for f in ("paper-reproduction.md", "figures/fig3_sensitivity.csv", "figures/fig3_sensitivity.png"):
        assert (earlier / f).read_bytes() == (tmp_path / f).read_bytes(), f


def test_bad_option_exit_status_2(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path), "--n-poses", "3"]) == 2
    assert "'--n-poses' option must be an integer >= 64; got 3" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["paper", "--n-poses", "many"])
    assert exc.value.code == 2


def test_report_states_the_computed_verdicts_and_findings(reproduction):
    """The Markdown is a template filled with computed values: its claim rows carry
    the verdicts of the predicates, and a finding that turns out otherwise reads otherwise."""
    from pipeline.paper.report import context, render

    _, result = reproduction
    ctx = context(result, 128, 3)
    doc = render(ctx)
    for claim in result.claims:
        assert f"| {claim.text} | **{claim.verdict}** | {claim.criterion} |" in doc
    assert "the linear model of the paper is within 3 standard errors" in doc or "is not within 3 standard errors" in doc
    flipped = render({**ctx, "linear_within": not ctx["linear_within"], "r23_reproduce": False, "reproduced": [], "not_reproduced": ["r2", "r3"]})
    assert ("is not within 3 standard errors" in flipped) == ctx["linear_within"]
    assert "`r2`, `r3` do not" in flipped and ", while `r2` and `r3` do" not in flipped
