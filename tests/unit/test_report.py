"""The report builder on the fixture reproduce directory (tests/fixtures/reproduce, real numbers).

The fixture (rebuilt by tests/fixtures/make_reproduce_fixture.py) lacks expt3b, expt3c and
expt4, has no capaci in expt5 and no provenance.json, so the "not run" paths run on real files;
its frontier/ holds the frontier app's runs of Expt-1, 2 and 5 at a 4 x 3 PI grid. The headline's
numbers are also checked on a hand-made run whose values are computed here.
Also the HTML page (reporting.html), provenance (reporting.provenance) and the paper registry
(valve_torchrl.paper) against conf/, the Makefile and the paper's own sums.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
from pathlib import Path

import pytest

from valve_torchrl import paper
from valve_torchrl.analysis.findings import VERDICTS, evaluate_findings
from valve_torchrl.reporting import report as R
from valve_torchrl.reporting.html import markdown_to_html
from valve_torchrl.reporting.provenance import write_provenance
from valve_torchrl.reporting.results import load_results

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "reproduce"
MISSING = ("expt3b_noise_plant_input", "expt3c_noise_plant_output", "expt4_vibration")


def load(rel: str):
    return json.loads((FIXTURE / rel).read_text())


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A copy of the fixture with its report built at the default places: (dir, md, html)."""
    root = tmp_path_factory.mktemp("report") / "reproduce"
    shutil.copytree(FIXTURE, root)
    md_path = R.build_report(root)
    return root, md_path.read_text(), (root / "report.html").read_text()


def table_after(md: str, heading: str) -> list[list[str]]:
    """The rows (header first, separator dropped) of the first table after a heading line."""
    lines = md.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("#") and heading in ln)
    while not lines[i].startswith("|"):
        i += 1
    rows = []
    while i < len(lines) and lines[i].startswith("|"):
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", lines[i].strip().strip("|"))]
        if not all(re.fullmatch(r"-+", c) for c in cells):
            rows.append(cells)
        i += 1
    return rows


def as_dict(rows: list[list[str]]) -> dict[str, dict[str, str]]:
    header = rows[0]
    return {r[0]: dict(zip(header, r, strict=True)) for r in rows[1:]}


def close(cell: str, value) -> bool:
    if value is None:
        return cell == "n/a"
    return float(cell) == pytest.approx(float(value), rel=1e-3, abs=1e-9)


# --------------------------------------------------------------------- the numbers
@pytest.mark.parametrize("expt", ["expt1_constant", "expt2_benchmark", "expt3a_noise_reference", "expt5_arbitrary"])
def test_single_case_tables_come_from_metrics_json(built, expt):
    _, md, _ = built
    table = as_dict(table_after(md, f"(`{expt}`)"))
    truth = load(f"eval/{expt}/metrics.json")
    for ctrl, metrics in truth.items():
        for key in R.METRIC_COLUMNS:
            assert close(table[ctrl][key], metrics[key]), (expt, ctrl, key)
    for ctrl in set(R.CONTROLLERS) - set(truth):  # expt5 has no capaci
        assert set(list(table[ctrl].values())[1:]) == {R.NOT_RUN}


@pytest.mark.parametrize("expt, case", [("expt1_doe", "L_high_friction_low"), ("expt1_doe", "L_low_friction_low"),
                                        ("expt6_perturbation", "benchmark_low")])
def test_case_tables_come_from_metrics_json(built, expt, case):
    _, md, _ = built
    table = as_dict(table_after(md, f"Case `{case}`"))
    truth = load(f"eval/{expt}/metrics.json")[case]
    for ctrl, metrics in truth.items():
        for key in ("iae", "overshoot_pct", "valve_travel", "valve_reversals", "control_tv"):
            assert close(table[ctrl][key], metrics[key]), (case, ctrl, key)


@pytest.mark.parametrize("expt", MISSING)
def test_missing_experiments_are_not_run_rows(built, expt):
    _, md, _ = built
    table = as_dict(table_after(md, f"(`{expt}`)"))
    assert set(table) == set(R.CONTROLLERS)
    assert all(set(list(row.values())[1:]) == {R.NOT_RUN} for row in table.values())
    assert f"`eval/{expt}/metrics.json` is missing" in md


def test_grades_table(built):
    _, md, _ = built
    table = as_dict(table_after(md, "Graded Learning"))
    training = load("train/training.json")
    stage = next(s for s in training["stages"] if s["grade"] == "I_2")
    row = table["I.2"]
    assert (row["paper episodes"], row["paper time (h)"]) == ("2000", "12.35")
    assert int(row["our episodes"]) == stage["episodes"]
    assert close(row["our wall time (s)"], stage["wall_s"])
    assert close(row["our wall time (min)"], stage["wall_s"] / 60)
    assert close(row["speed-up (x)"], 12.35 * 3600 / stage["wall_s"])
    total = table["Total"]
    assert (total["paper episodes"], total["paper time (h)"]) == ("8430", "39.05")
    assert int(total["our episodes"]) == sum(s["episodes"] for s in training["stages"])
    assert close(total["our wall time (s)"], sum(s["wall_s"] for s in training["stages"]))
    assert [r for r in table if r != "Total"] == [label for _, label, _, _ in paper.GRADES]


def test_stability_table(built):
    _, md, _ = built
    table = as_dict(table_after(md, "### Stability"))
    ddpg, pid = load("stability/ddpg/stability.json"), load("stability/pid/stability.json")
    fit = table["plant fit P (%)"]
    assert fit["paper"] == "97.15"
    assert close(fit["ddpg"], ddpg["P"]["fit_percent"]) and close(fit["pid"], pid["P"]["fit_percent"])
    assert close(table["plant MSE"]["paper"], 0.7921)
    gm, pm = table["gain margin (dB)"], table["phase margin (deg)"]
    assert (gm["paper"], pm["paper"]) == ("10.9", "68")
    # The fixture's PID loop has no phase crossover and its DDPG loop no gain crossover.
    assert pid["gm_infinite"] and gm["pid"] == "\u221e"
    assert close(gm["ddpg"], ddpg["gm_db"])
    assert ddpg["pm_infinite"] and pm["ddpg"] == "\u221e"
    assert close(pm["pid"], pid["pm_deg"])


# ------------------------------------------------------------------------ headline
def log_interp(front_w, front_c, travel):
    """The front's IAE at a travel, linear in log10(travel) (written here, not the code's)."""
    lw = [math.log10(w) for w in front_w]
    for (w0, c0), (w1, c1) in zip(zip(lw, front_c, strict=True), zip(lw[1:], front_c[1:], strict=True),
                                  strict=False):
        if w0 <= math.log10(travel) <= w1:
            return c0 + (c1 - c0) * (math.log10(travel) - w0) / (w1 - w0)
    return front_c[-1] if math.log10(travel) > lw[-1] else None


def hand_frontier(experiment, pid_iae=35780.0):
    """Three front members (travel 10, 100, 1000 at IAE 30000, 20000, 10000) and a dominated one."""
    pts = [{"Kp": 1.0, "Ki": 0.01, "iae": c, "valve_travel": w, "valve_reversals": 1.0}
           for c, w in ((30000.0, 10.0), (20000.0, 100.0), (10000.0, 1000.0), (40000.0, 50.0))]
    return {"experiment": experiment, "family": "pi", "mode": "grid", "n_members": 4, "points": pts,
            "front_travel": [0, 1, 2], "front_reversals": [0], "named": {"pid": {"iae": pid_iae, "valve_travel": 123.4}}}


def _write(path: Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))


def test_results_older_than_the_policy_are_named_stale(tmp_path):
    """A retrain left the evaluation of the earlier policy: the report read it as the policy's own."""
    import os

    root = tmp_path / "r"
    pid = {"iae": 35780.0, "valve_travel": 123.4}
    for expt in ("expt2_benchmark", "expt5_arbitrary"):
        _write(root / "eval" / expt / "metrics.json", {"pid": pid, "ddpg": {"iae": 12000.0, "valve_travel": 300.0}})
    _write(root / "frontier" / "expt2_benchmark" / "frontier.json", hand_frontier("expt2_benchmark"))
    (root / "train").mkdir()
    (root / "train" / "policy.pt").write_bytes(b"stands in for the retrained policy")
    os.utime(root / "eval" / "expt5_arbitrary" / "metrics.json", (1_600_000_000, 1_600_000_000))  # evaluated after
    for p in (root / "eval" / "expt2_benchmark" / "metrics.json", root / "frontier" / "expt2_benchmark" / "frontier.json"):
        os.utime(p, (1_500_000_000, 1_500_000_000))
    os.utime(root / "train" / "policy.pt", (1_550_000_000, 1_550_000_000))
    md = R.build_report(root).read_text()
    (line,) = [ln for ln in md.splitlines() if ln.startswith("**Stale:**")]
    assert "`eval/expt2_benchmark/metrics.json`, `frontier/expt2_benchmark/frontier.json`." in line
    assert "expt5_arbitrary" not in line


def test_headline_on_a_hand_made_run(tmp_path):
    root, mid = tmp_path / "r", 10 ** 2.5
    pid = {"iae": 35780.0, "valve_travel": 123.4}
    _write(root / "eval" / "expt2_benchmark" / "metrics.json", {"pid": pid, "ddpg": {"iae": 12000.0, "valve_travel": mid}})
    _write(root / "eval" / "expt5_arbitrary" / "metrics.json", {"pid": pid, "ddpg": {"iae": 19000.0, "valve_travel": mid}})
    _write(root / "eval" / "expt1_constant" / "metrics.json", {"pid": pid, "ddpg": {"iae": 9000.0, "valve_travel": mid}})
    _write(root / "frontier" / "expt2_benchmark" / "frontier.json", hand_frontier("expt2_benchmark"))
    _write(root / "frontier" / "expt5_arbitrary" / "frontier.json", hand_frontier("expt5_arbitrary"))
    _write(root / "frontier" / "expt1_constant" / "frontier.json",
           hand_frontier("expt1_constant", pid_iae=30000.0))  # another config
    md = R.build_report(root).read_text()
    assert md.index("## Headline") < md.index("## Results beside the paper")
    vs_pid = as_dict(table_after(md, "### RL against the paper's PID"))
    assert vs_pid["Expt-2"]["RL IAE"] == "12000" and vs_pid["Expt-2"]["PID IAE"] == "35780"
    assert close(vs_pid["Expt-2"]["RL / PID IAE"][1:], 12000.0 / 35780.0)
    assert close(vs_pid["Expt-5"]["RL / PID valve travel"][1:], mid / 123.4)
    vs_front = as_dict(table_after(md, "### RL against the best PI at equal valve travel"))
    e2, e5, e1 = vs_front["Expt-2"], vs_front["Expt-5"], vs_front["Expt-1"]
    beats = "RL beats the best PI (<= x0.95)"
    assert close(e2["best PI's IAE at RL's travel"], 15000.0) and close(e2["RL / best PI IAE"][1:], 0.8)
    # IAE 12000 is 0.8 of the way from 20000 (travel 100) to 10000 (travel 1000), in log10(travel).
    assert close(e2["travel the front needs for RL's IAE"], 10 ** 2.8)
    assert close(e2["RL travel / that"][1:], 10 ** -0.3) and e2[beats] == "**yes**"
    assert close(e5["RL / best PI IAE"][1:], 19000.0 / 15000.0) and e5[beats] == "**no**"
    assert close(e5["travel the front needs for RL's IAE"], 10 ** 2.1)
    assert close(e2["PID / best PI IAE at the PID's travel"][1:], 35780.0 / log_interp([10, 100, 1000],
                                                                                      [30000, 20000, 10000], 123.4))
    assert e2["front"] == "pi grid, 4 members"
    assert e1["best PI's IAE at RL's travel"] == R.NOT_RUN and e1[beats] == R.NOT_RUN  # refused
    (note,) = [ln for ln in md.splitlines() if ln.startswith("- expt1_constant: ")]
    assert "simulated another experiment config: its PID iae 30000.0 against the evaluation's 35780.0" in note
    assert ("RL's IAE is below the paper's PID's on 3 of 3 experiments with both; RL beats the best PI at its own "
            "valve travel (an IAE at most 0.95 x the front's there) on 1 of 2 experiments with a front.") in md
    findings = {r[0].split(":")[0] + (" front" if "best PI" in r[0] else ""): r[2]
                for r in table_after(md, "## Findings")[1:]}
    assert (findings["Expt-1 front"], findings["Expt-2 front"], findings["Expt-5 front"]) == (
        "**not run**", "**reproduced**", "**not reproduced**")


def test_headline_on_the_fixture(built):
    """The fixture's frontier runs (the app at a 4 x 3 grid) against its evaluations, re-read here."""
    _, md, _ = built
    vs_front = as_dict(table_after(md, "### RL against the best PI at equal valve travel"))
    for expt, label in (("expt1_constant", "Expt-1"), ("expt2_benchmark", "Expt-2"), ("expt5_arbitrary", "Expt-5")):
        doc, rl = load(f"frontier/{expt}/frontier.json"), load(f"eval/{expt}/metrics.json")["ddpg"]
        front = [doc["points"][i] for i in doc["front_travel"]]
        want = log_interp([p["valve_travel"] for p in front], [p["iae"] for p in front], rl["valve_travel"])
        row = vs_front[label]
        assert close(row["best PI's IAE at RL's travel"], want), expt
        assert close(row["RL / best PI IAE"][1:], rl["iae"] / want)
        assert row["RL beats the best PI (<= x0.95)"] == ("**yes**" if rl["iae"] <= 0.95 * want else "**no**")
        assert row["front"] == f"pi grid, {len(doc['points'])} members"


def test_findings_table_matches_the_rules(built):
    root, md, _ = built
    rows = table_after(md, "## Findings")
    assert rows[0] == ["claim", "our numbers", "verdict"]
    res = load_results(root)
    assert set(res.fronts) == {"expt1_constant", "expt2_benchmark", "expt5_arbitrary"}
    expected = evaluate_findings(res.experiments, res.traces, res.fronts)
    assert len(rows) - 1 == len(expected)
    for row, f in zip(rows[1:], expected, strict=True):
        assert row[0] == f.claim and row[2] == f"**{f.verdict}**"
        assert f.verdict in VERDICTS
    verdicts = {f.key: f.verdict for f in expected}
    assert verdicts["expt3b_noise_plant_input"] == "not run"
    assert verdicts["expt1_pid"] != "not run"  # Expt-1 ran: judged on its numbers
    assert verdicts["expt2_front"] != "not run"  # the fixture's frontier ran with the evaluation's config


def test_sections_and_headings(built):
    _, md, _ = built
    headings = [ln for ln in md.splitlines() if ln.startswith("#")]
    for h in ("# Reproduction report", "## Headline", "### RL against the paper's PID",
              "### RL against the best PI at equal valve travel", "## Results beside the paper", "### Experiments",
              "### Graded Learning", "### Stability", "## Findings", "## Seeds aggregate", "## Provenance"):
        assert any(x.startswith(h) for x in headings), h
    for e in paper.EXPERIMENTS:
        assert any(f"(`{e.name}`)" in x for x in headings), e.name
        for case in e.cases:
            assert f"##### Case `{case}`" in headings


# ----------------------------------------------------------------------- links, html
def test_every_link_points_to_an_existing_file(built):
    root, md, _ = built
    links = re.findall(r"!?\[[^\]]*\]\(([^)]+)\)", md)
    assert links
    for link in links:
        assert not link.startswith(("http:", "https:", "/")), link
        assert (root / link).is_file(), link
    # Every figure of the fixture that the report knows about is shown.
    shown = {Path(link).name for link in links}
    for png in ("expt1_constant.png", "expt1_doe_grid.png", "expt6_perturbation_grid.png", "benchmark_low.png",
                "learning_curves.png", "stability_bode.png", "stability_step.png", "frontier.png"):
        assert png in shown
    assert sum(Path(link).name == "frontier.png" for link in links) == 3  # Expt-1, 2 and 5


def test_html_is_self_contained(built):
    _, md, html = built
    n_images = len(re.findall(r"^!\[", md, flags=re.M))
    assert html.count('src="data:image/png;base64,') == n_images > 0
    assert "http://" not in html and "https://" not in html
    assert re.findall(r'src="(?!data:)', html) == []
    assert re.findall(r'href="(?!#)', html) == []
    assert "<table>" in html and "<h2" in html


def test_markdown_to_html_subset(tmp_path):
    md = ("# T <x>\n\nsome `a|b` and **bold** and *it* and [f](file.txt)\n\n"
          "| a | b |\n| --- | --- |\n| 1 \\| 2 | <script> |\n\n- one\n- two\n\n![missing](nope.png)\n")
    html = re.sub(r">\s+<", "><", markdown_to_html(md, tmp_path))  # layout whitespace between tags
    assert '<h1 id="t-x">T &lt;x&gt;</h1>' in html
    assert "<code>a|b</code>" in html and "<strong>bold</strong>" in html and "<em>it</em>" in html
    assert "<td>1 | 2</td>" in html and "&lt;script&gt;" in html and "<script>" not in html
    assert "<ul><li>one</li><li>two</li></ul>" in html
    assert "href" not in html and "missing figure" in html


def test_a_figure_whose_path_has_a_space_is_embedded(tmp_path):
    """A bare destination with a space is no image in CommonMark: the HTML embedded none of them."""
    from valve_torchrl.reporting.tables import figure

    png = tmp_path / "my runs" / "fig (1).png"
    png.parent.mkdir()
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 16)
    (tmp_path / "out").mkdir()
    lines = figure(png, "a figure", tmp_path / "out")
    assert lines[0] == "![a figure](<../my runs/fig (1).png>)"
    html = markdown_to_html("\n".join(lines), tmp_path / "out")
    assert html.count('src="data:image/png;base64,') == 1 and "missing figure" not in html


# ----------------------------------------------------------------- missing inputs
def test_empty_directory_is_all_not_run(tmp_path):
    md = R.build_report(tmp_path).read_text()
    assert "![" not in md
    for e in paper.EXPERIMENTS:
        if not e.cases:
            rows = as_dict(table_after(md, f"(`{e.name}`)"))
            assert all(set(list(r.values())[1:]) == {R.NOT_RUN} for r in rows.values())
    grades = as_dict(table_after(md, "Graded Learning"))
    assert grades["I.1"]["our episodes"] == R.NOT_RUN and grades["I.1"]["paper episodes"] == "930"
    stab = as_dict(table_after(md, "### Stability"))
    assert stab["plant fit P (%)"]["ddpg"] == R.NOT_RUN and stab["plant fit P (%)"]["paper"] == "97.15"
    findings = table_after(md, "## Findings")[1:]
    assert {r[2] for r in findings} == {"**not run**"}
    vs_front = as_dict(table_after(md, "### RL against the best PI at equal valve travel"))
    assert all(set(list(r.values())[1:]) == {R.NOT_RUN} for r in vs_front.values()) and len(vs_front) == 3
    prov = as_dict(table_after(md, "## Provenance"))
    assert prov["total wall time"]["value"] == R.NOT_RUN
    assert (tmp_path / "report.html").is_file()


def test_missing_stability_and_figure(tmp_path):
    root = tmp_path / "r"
    shutil.copytree(FIXTURE, root)
    shutil.rmtree(root / "stability" / "ddpg")
    (root / "eval" / "expt2_benchmark" / "expt2_benchmark.png").unlink()
    md = R.build_report(root).read_text()
    stab = as_dict(table_after(md, "### Stability"))
    assert stab["gain margin (dB)"]["ddpg"] == R.NOT_RUN
    assert stab["gain margin (dB)"]["pid"] == "\u221e"
    assert "expt2_benchmark.png" not in md
    assert "stability/ddpg" not in re.sub(r"`[^`]*`", "", md)  # no link, only the note


def test_a_present_but_unreadable_file_is_not_called_missing(tmp_path):
    """A truncated metrics.json (a copy cut short) used to read 'is missing', though the file is there."""
    root = tmp_path / "r"
    shutil.copytree(FIXTURE, root)
    path = root / "eval" / "expt2_benchmark" / "metrics.json"
    path.write_text(path.read_text()[:40])
    (root / "stability" / "ddpg" / "stability.json").write_text("{")
    md = R.build_report(root).read_text()
    assert "`eval/expt2_benchmark/metrics.json` is present but unreadable (the log names the error)" in md
    assert "`stability/ddpg/stability.json` is present but unreadable" in md
    assert "`eval/expt2_benchmark/metrics.json` is missing" not in md
    # the headline's note too (it read "RL not evaluated" alone)
    assert ("- expt2_benchmark: RL not evaluated (`eval/expt2_benchmark/metrics.json` is present but "
            "unreadable (the log names the error))") in md


def test_no_reproduce_dir_raises(tmp_path):
    with pytest.raises(FileNotFoundError, match="reproduce_dir"):
        R.build_report(tmp_path / "absent")
    with pytest.raises(ValueError, match="all null"):
        R.run_report(None, None)
    with pytest.raises(FileNotFoundError, match="no train/"):
        R.run_report(tmp_path)


# ----------------------------------------------------------------------- provenance
def test_provenance_from_training_json_without_provenance(built):
    _, md, _ = built
    prov = as_dict(table_after(md, "## Provenance"))
    training = load("train/training.json")
    assert prov["seed"]["value"] == str(training["seed"])
    assert "training only" in prov["total wall time"]["value"]
    assert close(prov["total wall time"]["value"].split()[0], training["wall_s"])
    digest = hashlib.sha256((FIXTURE / "train" / ".hydra" / "config.yaml").read_bytes()).hexdigest()
    assert prov["config hash (sha256 of `train/.hydra/config.yaml`)"]["value"] == digest
    for pkg in ("python", "torch", "torchrl", "tensordict", "hydra-core", "omegaconf", "control", "numpy",
                "scipy", "platform"):
        assert pkg in prov


def test_write_provenance_merges_and_is_reported(tmp_path):
    root = tmp_path / "r"
    shutil.copytree(FIXTURE, root)
    write_provenance(root, {"train": 100.0}, started="2026-01-01T00:00:00+00:00",
                     finished="2026-01-01T00:01:40+00:00")
    path = write_provenance(root, {"eval": 20.0, "train": 110.0}, finished="2026-01-01T00:02:30+00:00")
    doc = json.loads(path.read_text())
    assert doc["started"] == "2026-01-01T00:00:00+00:00"  # the first call's start is kept
    assert doc["wall_s"] == 150.0
    assert doc["steps"] == {"train": 110.0, "eval": 20.0} and doc["steps_wall_s"] == 130.0
    assert doc["versions"]["torch"] and doc["versions"]["python"]
    md = R.build_report(root).read_text()
    prov = as_dict(table_after(md, "## Provenance"))
    assert prov["total wall time"]["value"].startswith("150 s")
    assert "recorded by the pipeline" in md
    assert prov["started"]["value"] == "2026-01-01T00:00:00+00:00"
    assert "| train | 110 |" in md and "| eval | 20 |" in md


def test_an_unreadable_provenance_is_kept_aside_not_overwritten(tmp_path):
    """A truncated record was read as empty and overwritten: its steps gone, unseen."""
    write_provenance(tmp_path, {"train": 5000.0, "eval": 300.0}, finished="2026-01-01T02:00:00")
    cut = (tmp_path / "provenance.json").read_text()[:40]
    (tmp_path / "provenance.json").write_text(cut)
    doc = json.loads(write_provenance(tmp_path, {"report": 5.0}, finished="2026-01-01T03:00:00").read_text())
    assert doc["steps"] == {"report": 5.0}
    assert (tmp_path / "provenance.json.unreadable").read_text() == cut


def test_write_provenance_default_start_is_finish_minus_steps(tmp_path):
    doc = json.loads(write_provenance(tmp_path, {"a": 30.0, "b": 30.0},
                                      finished="2026-01-01T01:00:00").read_text())
    assert doc["started"] == "2026-01-01T00:59:00+00:00" and doc["wall_s"] == 60.0


# ------------------------------------------------------------------------ aggregate
def test_seeds_aggregate_is_embedded(tmp_path):
    from valve_torchrl.analysis.aggregate import aggregate
    from valve_torchrl.reporting.aggregate import write_aggregate

    root = tmp_path / "reproduce"
    shutil.copytree(FIXTURE, root)
    runs = [{"arm": "graded", "seed": s, "name": f"graded_s{s}", "metrics": {"expt2_benchmark": {"iae": v}}}
            for s, v in enumerate([10.0, 12.0, 14.0])]
    agg = aggregate({"experiments": ["expt2_benchmark"], "runs": runs, "pid": {"expt2_benchmark": {"iae": 11.0}}},
                    reps=50)
    # found beside the run: <reproduce_dir>-seeds/aggregate/aggregate.json, a dict, not Markdown
    write_aggregate(agg, tmp_path / "reproduce-seeds" / "aggregate")
    md = R.build_report(root).read_text()
    assert "### `expt2_benchmark`" in md  # its sections one level below the report's heading
    rows = as_dict(table_after(md, "### `expt2_benchmark`"))
    assert rows["graded"]["IAE"] == "12 [11, 13]" and rows["graded"]["beats PID"] == "1/3"  # by hand
    assert md.count("Seeds aggregate") == 1
    assert "#### Interquartile mean" in md


# ------------------------------------------------------------------------ contracts
def test_constants_agree_with_their_sources():
    from valve_torchrl.plant.metrics import METRIC_KEYS

    assert R.METRIC_COLUMNS == METRIC_KEYS
    # The paper prints its Graded-Learning totals; they are the sums of its rows.
    assert sum(g.episodes for g in paper.GRADES) == paper.TOTAL_EPISODES == 8430
    assert sum(g.hours for g in paper.GRADES) == pytest.approx(paper.TOTAL_HOURS)


def test_paper_registry_matches_the_configs_and_the_makefile():
    from valve_torchrl.config import CONF_DIR

    assert set(paper.EXPERIMENT_NAMES) == {p.stem for p in (CONF_DIR / "experiment").glob("*.yaml")}
    makefile = (CONF_DIR.parent / "Makefile").read_text()
    (line,) = [ln for ln in makefile.splitlines() if ln.startswith("EXPERIMENTS :=")]
    assert tuple(line.split(":=")[1].strip().split(",")) == paper.EXPERIMENT_NAMES  # the paper's order
    assert {g.option for g in paper.GRADES} | {"nominal"} == {p.stem for p in (CONF_DIR / "grade").glob("*.yaml")}
    for g in paper.GRADES:  # conf/grade/<option>.yaml carries the paper's budget
        assert f"episodes: {g.episodes}" in (CONF_DIR / "grade" / f"{g.option}.yaml").read_text()
    for name in ("expt1_doe", "expt6_perturbation"):  # the cases the report lists are the config's
        cases = (CONF_DIR / "experiment" / f"{name}.yaml").read_text()
        assert all(f"{c}:" in cases for c in paper.experiment(name).cases), name
    with pytest.raises(KeyError, match="unknown 'expt9'"):
        paper.experiment("expt9")


def test_report_config_composes(compose_cfg):
    cfg = compose_cfg("report", ["seeds_dir=runs/reproduce-seeds", "reproduce_dir=null"])
    assert cfg.reproduce_dir is None and cfg.seeds_dir == "runs/reproduce-seeds"
    assert cfg.experiments is None  # every experiment the seeds pipeline evaluated


def test_run_report_builds_into_the_run(tmp_path):
    root = tmp_path / "r"
    shutil.copytree(FIXTURE, root)
    out = R.run_report(root)
    assert out == {"sweep": None, "study": None, "aggregate": None, "report": root / "report.md"}
    assert (root / "report.html").is_file()


# ------------------------------------------------------------------ Graded-Learning table
def test_graded_learning_rows_by_hand():
    """Grade VI, 100 episodes in 60 s against the paper's 2000 in 7.59 h: 455.4x the paper's time
    and 22.77x per episode ((7.59 h / 2000) / (60 s / 100)); a grade the paper lacks (``nominal``)
    has no speed-up ("-", it read 0); a stage without its clock reads n/a (it read 0 s and an
    infinite speed-up); the total is over the paper's grades only (it added ``nominal``)."""
    from valve_torchrl.reporting.report import grades_rows

    rows = {r[0]: r for r in grades_rows({"stages": [
        {"grade": "VI", "episodes": 100, "wall_s": 60.0}, {"grade": "nominal", "episodes": 50, "wall_s": 30.0},
        {"grade": "V", "episodes": 10, "wall_s": None}]})}
    assert rows["VI"][3:] == ["100", "60", "1", "455.4", "22.77"]
    assert rows["nominal"][1:] == ["-", "-", "50", "30", "0.5", "-", "-"]
    assert rows["V"][3:] == ["10", "n/a", "n/a", "n/a", "n/a"]
    assert rows["IV"][3] == "not run"
    total = rows["Total (the paper's grades)"]
    assert total[3] == "110" and total[4:] == ["n/a"] * 4  # V has no clock: no total time either
    only = {r[0]: r for r in grades_rows({"stages": [{"grade": "VI", "episodes": 100, "wall_s": 60.0}]})}
    # 39.05 h / 60 s = 2343x; per episode (39.05 h / 8430) / (60 s / 100) = 27.79x
    assert only["Total"][3:] == ["100", "60", "1", "2343", "27.79"]
