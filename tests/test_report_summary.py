"""The bench report's summary, contents and flags on degenerate figures (reports/summary.py,
the list/toc blocks of reports/render.py)."""

import math
import re

from ranger_est.reports.render import heading_anchors, render_html, render_markdown
from ranger_est.reports.summary import (
    FLAG,
    findings,
    headline_blocks,
    is_exact,
    nees_verdict,
    zero_flagged,
)

BAND = {"band_lower": 1.47, "band_upper": 7.78}
RMSE_KEYS = ("theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s")


def _scores(rmse, rate_p90, nees_mean=None):
    """One estimator's scores in the form of results.json (only the fields the summary reads)."""
    rate = {"p60_rad_s": rate_p90 / 2, "p90_rad_s": rate_p90, "samples": 1000}
    return {
        "status": "ok",
        "rmse": dict(zip(RMSE_KEYS, rmse, strict=True)),
        "rate_noise": {"theta_dot": dict(rate), "phi_dot": dict(rate)},
        "drift": {"theta": {"10": {"mean_rad": rmse[0], "max_rad": rmse[0]}}},
        "nees": None if nees_mean is None else {"mean_nees": nees_mean, **BAND, "fraction_in_band": 0.5},
    }


def _results():
    held = _scores((0.0067, 0.0, 0.0068, 0.0), 0.0, nees_mean=1.55)  # rates held at the prior 0
    return {
        "datasets": {
            "rest": {"estimators": {
                "ekf": held,
                "legacy": _scores((0.0035, 0.004, 0.0069, 0.012), 0.0065),
                "truth": _scores((0.0, 0.0, 0.0, 0.0), 0.0),
                "broken": {"status": "failed", "message": "x"},
            }},
            "balance-closed-loop": {"estimators": {
                "ekf": _scores((0.0038, 0.02, 0.004, 0.05), 0.03, nees_mean=4110.0),
                "legacy": _scores((0.0131, 0.03, 0.004, 0.05), 0.03),
            }},
        },
        "closed_loop": {"status": "ok", "trials": 4, "results": [
            {"estimator": "ekf", "controller": "lqr", "status": "ok", "balanced_fraction": 0.75},
            {"estimator": "legacy", "controller": "lqr", "status": "failed"},
        ]},
    }


def test_nees_verdict_is_the_band():
    assert nees_verdict({"mean_nees": 4110.0, **BAND}) == "covariance too small"
    assert nees_verdict({"mean_nees": 1.0, **BAND}) == "covariance too large"
    assert nees_verdict({"mean_nees": 4.0, **BAND}) is None
    assert nees_verdict({"mean_nees": 7.78, **BAND}) is None  # the band's edge is inside
    assert nees_verdict({"mean_nees": math.nan, **BAND}) is None
    assert nees_verdict(None) is None


def test_only_exact_zeros_of_a_non_oracle_are_flagged():
    results = _results()
    rest = results["datasets"]["rest"]["estimators"]
    assert is_exact(rest["truth"]) and not is_exact(rest["ekf"])
    assert zero_flagged(0.0, rest["ekf"])
    assert not zero_flagged(0.0, rest["truth"])  # the oracle: exact by construction
    assert not zero_flagged(1e-300, rest["ekf"])  # tiny is not held
    assert not zero_flagged(None, rest["ekf"])


def test_findings_name_each_degenerate_figure_once():
    found = findings(_results())
    assert len(found) == 2
    assert found[0].startswith("`ekf` on `rest`: exact 0 in ")
    for part in ("θ̇ rate-noise 60 % bound", "θ̇ rate-noise 90 % bound", "φ̇ rate-noise 90 % bound",
                 "RMSE θ̇", "RMSE φ̇"):
        assert part in found[0]
    assert "RMSE θ," not in found[0] and "drift" not in found[0]  # nonzero figures are not named
    assert found[1] == "`ekf` on `balance-closed-loop`: mean NEES 4.11e+03 outside 1.47 – 7.78 (covariance too small)"
    # The ekf's consistent NEES on rest (1.55 in 1.47-7.78) and everything of legacy/truth: no flag.
    assert not any("legacy" in f or "truth" in f for f in found)


def test_headline_ranks_without_the_oracle_and_counts_the_flags():
    blocks = headline_blocks(_results())
    assert blocks[0] == ("h2", "Summary") and blocks[-1] == ("toc",)
    items = blocks[1][1]
    assert items[0] == "`rest`: RMSE θ (rad), best first: `legacy` 0.0035, `ekf` 0.0067."
    assert items[1] == "`balance-closed-loop`: RMSE θ (rad), best first: `ekf` 0.0038, `legacy` 0.0131."
    assert items[2] == "Closed loop, fraction of 4 trials balanced: `ekf` with lqr 0.75."
    assert items[3].startswith(f"2 flagged ({FLAG}) degenerate figures: ")
    clean = _results()
    clean["datasets"].pop("balance-closed-loop")
    clean["datasets"]["rest"]["estimators"].pop("ekf")
    assert headline_blocks(clean)[1][1][-1] == "No figure flagged degenerate."


def test_anchors_are_githubs_slugs_numbered_on_repeats():
    blocks = [("h1", "ranger_est: drift and noise benchmark"), ("h2", "Dataset `rest-standby`"),
              ("h3", "Drift (the form of the paper's Table 3)"), ("h2", "Dataset `walking`"),
              ("h3", "Drift (the form of the paper's Table 3)"),
              ("h2", "Closed loop: does the robot balance with this estimator?"),
              ("h2", "The legacy estimator's own variables (Figures C-12 and C-13)")]
    assert heading_anchors(blocks) == [
        "ranger_est-drift-and-noise-benchmark", "dataset-rest-standby", "drift-the-form-of-the-papers-table-3",
        "dataset-walking", "drift-the-form-of-the-papers-table-3-1",
        "closed-loop-does-the-robot-balance-with-this-estimator",
        "the-legacy-estimators-own-variables-figures-c-12-and-c-13"]


def test_contents_link_every_section_in_markdown_and_html():
    blocks = [("h1", "Report"), *headline_blocks(_results()), ("h2", "Dataset `rest`"), ("h3", "Drift"),
              ("p", "text"), ("h2", "Dataset `walking`"), ("h3", "Drift"), ("h2", "Provenance")]
    md = render_markdown(blocks)
    links = re.findall(r"^- \[(.*)\]\(#([^)]*)\)$", md, flags=re.M)
    assert [a for _, a in links] == ["summary", "dataset-rest", "dataset-walking", "provenance"]
    assert "- `rest`: RMSE θ (rad), best first" in md  # the summary as a list
    page = render_html(blocks, {})
    ids = re.findall(r'<h[123] id="([^"]*)">', page)
    hrefs = re.findall(r'<a href="#([^"]*)">', page)
    assert hrefs == ["summary", "dataset-rest", "dataset-walking", "provenance"]
    assert set(hrefs) <= set(ids) and ids.count("drift") == 1 and "drift-1" in ids
    assert page.count("<li>") == 4 + 4  # summary items, then contents entries
