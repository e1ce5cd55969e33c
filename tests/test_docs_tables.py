"""The results tables the README and ``docs/*.md`` print, recomputed from the committed rows.

Each test reads a table out of the markdown, recomputes its numbers from the committed data
(``runs.jsonl`` of ``docs/table1*/`` and ``docs/studies/*/``, the start-up bench's json,
``docs/faults.json``) with the project's own code, and compares them to the printed precision:
a table that drifts from its data fails here. Tables whose data were never committed (bench
runs of an older controller, timings) say so next to them in the doc and are not tested.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from avs_viz.experiments import read_rows
from avs_viz.experiments.provenance import provenance_text
from avs_viz.experiments.report import write_report
from avs_viz.experiments.studyfile import load_study
from avs_viz.experiments.table1 import PAPER_TABLE1, markdown, summarise

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
TABLE1_DIRS = ("table1", "table1_geometric", "table1_plant_paper", "table1_plant_paper_geometric")
SPEEDS = (150, 300, 600, 750, 900, 1200)


def tables(text: str) -> list[list[list[str]]]:
    """Every markdown table of ``text``: a list of rows (header first, the ``---`` row left
    out), each a list of its cells' text (``\\|`` inside a cell is a literal bar)."""
    out, cur = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                cur.append(cells)
        elif cur:
            out.append(cur)
            cur = []
    return out


def table_after(path: Path, marker: str) -> list[list[str]]:
    """The first table of ``path`` after the text ``marker`` (which must occur once)."""
    text = path.read_text()
    assert text.count(marker) == 1, f"{path.name}: {marker!r} found {text.count(marker)} times"
    found = tables(text[text.index(marker) :])
    assert found, f"{path.name}: no table after {marker!r}"
    return found[0]


def printed(cell: str) -> list[str]:
    """The numbers a cell prints, as printed (``"0.46 (7.9)"`` -> ``["0.46", "7.9"]``)."""
    return re.findall(r"-?\d+(?:\.\d+)?", cell.replace("**", ""))


def agrees(text: str, value: float) -> bool:
    """``value`` rounds to ``text`` at the precision ``text`` is printed with."""
    decimals = len(text.partition(".")[2])
    return abs(value - float(text)) <= 0.5 * 10.0**-decimals + 1e-9


def assert_numbers(cell: str, values, where: str) -> None:
    nums = printed(cell)
    assert len(nums) == len(values), f"{where}: {cell!r} against {values}"
    for t, v in zip(nums, values):
        assert agrees(t, v), f"{where}: printed {t}, the data give {v:.6g} ({cell!r})"


def _table1_doc(name: str) -> tuple[dict, dict]:
    folder = DOCS / name
    return json.loads((folder / "table1.json").read_text()), read_rows(folder)


# --- Table 1 (docs/table1*/): the files, from their rows -------------------------------------------


@pytest.mark.parametrize("name", TABLE1_DIRS)
def test_table1_json_and_md_are_what_the_committed_rows_give(name):
    """``summarise`` over ``runs.jsonl`` (each row placed in its cell by the folder's own study
    file) gives ``table1.json``'s table, and ``markdown`` of it gives ``table1.md`` word for word,
    with the code's commit named."""
    folder = DOCS / name
    doc, rows = _table1_doc(name)
    study = load_study(folder / "study.toml")
    results = [(dict(r.cell)["variant"], float(dict(r.cell)["speed"]), rows[r.key]) for r in study.runs]
    assert len(results) == len(rows) == doc["runs_reused"] and doc["runs_computed"] == 0
    table = summarise(results, SPEEDS)
    for ctrl, col in table.items():
        for speed, cell in col["rows"].items():
            got = doc["table"][ctrl]["rows"][speed]
            for k, v in cell.items():
                assert got[k] == (v if v is None else pytest.approx(v, rel=1e-12, abs=1e-12)), (name, ctrl, speed, k)
    assert doc["code"] == provenance_text(rows.values()) and doc["code"].startswith("Code: avs-viz")
    assert (folder / "table1.md").read_text() == markdown(dict(doc, table=table))
    assert doc["code"] in (folder / "table1.md").read_text()


def test_table1_std_is_the_sample_std():
    """A cell's ± is the sample standard deviation (ddof=1) of its seeds' mean errors."""
    doc, rows = _table1_doc("table1_geometric")
    cell = doc["table"]["paper3"]["rows"]["1200"]
    runs = [r for r in doc["runs"] if r["controller"] == "paper3" and r["speed_mm_s"] == 1200.0]
    vals = [r["mean_error_px"] for r in runs]
    assert len(vals) == 3 and cell["std"] == pytest.approx(np.std(vals, ddof=1), rel=1e-12)
    assert cell["std"] > np.std(vals) * 1.2  # sqrt(3/2) = 1.22: not the population std


@pytest.mark.parametrize(
    "name, marker",
    [
        ("table1", "docs/table1`); mean left-image error"),
        ("table1_geometric", "(`--vision geometric`, 3 seeds;"),
    ],
)
def test_readme_table1_is_the_committed_table1_md(name, marker):
    readme = table_after(README, marker)
    committed = tables((DOCS / name / "table1.md").read_text())[0]
    assert readme == committed


def _mean_max(doc: dict, ctrl: str, speed: int) -> tuple[float, float]:
    row = doc["table"][ctrl]["rows"][str(speed)]
    assert row["failed"] == 0
    return row["mean"], row["max"]


def _paper_columns(row: list[str], speed: int, where: str) -> None:
    prop, conv = PAPER_TABLE1[speed]
    assert_numbers(row[1], [prop], where)
    assert row[2] == "fails" if conv is None else agrees(row[2], conv), where


def test_readme_paper_plant_table():
    """README, "Table 1 under the paper plant": mean (max) per controller, from
    ``docs/table1_plant_paper``."""
    doc, _ = _table1_doc("table1_plant_paper")
    tab = table_after(README, "Table 1 under the paper plant, render vision, 5 seeds")
    assert [r[0] for r in tab[1:]] == [str(s) for s in SPEEDS]
    for row, speed in zip(tab[1:], SPEEDS):
        _paper_columns(row, speed, f"README paper plant {speed}")
        for cell, ctrl in zip(row[3:], ("projective12", "conventional", "paper3", "dynamic-broyden")):
            assert_numbers(cell, _mean_max(doc, ctrl, speed), f"README paper plant {speed} {ctrl}")


def test_hardware_md_table1_under_the_paper_plant():
    """docs/hardware.md: the ideal plant's Table 1 (``docs/table1``) beside the paper plant's."""
    ideal, _ = _table1_doc("table1")
    paper, _ = _table1_doc("table1_plant_paper")
    tab = table_after(DOCS / "hardware.md", "(`docs/table1`, 3 seeds) beside it:")
    assert [r[0] for r in tab[1:]] == [str(s) for s in SPEEDS]
    cols = [(ideal, "projective12"), (ideal, "conventional")]
    cols += [(paper, c) for c in ("projective12", "conventional", "paper3", "dynamic-broyden")]
    for row, speed in zip(tab[1:], SPEEDS):
        _paper_columns(row, speed, f"hardware.md {speed}")
        for cell, (doc, ctrl) in zip(row[3:], cols):
            assert_numbers(cell, _mean_max(doc, ctrl, speed), f"hardware.md {speed} {ctrl}")


def test_readme_figures_of_table1():
    """Figures the README's text quotes from the Table 1 folders."""
    render, _ = _table1_doc("table1")
    geo, _ = _table1_doc("table1_geometric")
    plant, _ = _table1_doc("table1_plant_paper")
    plant_geo, _ = _table1_doc("table1_plant_paper_geometric")
    text = " ".join(README.read_text().split())

    def means(doc, ctrl):
        return [doc["table"][ctrl]["rows"][str(s)]["mean"] for s in SPEEDS]

    # "render: 0.35-9.80 px against 3.14-15.76"
    p3, conv = means(render, "paper3"), means(render, "conventional")
    assert f"render: {p3[0]:.2f}-{p3[-1]:.2f} px against {conv[0]:.2f}-{conv[-1]:.2f}" in text
    # "18x lower at 150 mm/s and 6.7x at 300"
    ratio = np.divide(conv, means(render, "projective12"))
    assert f"{ratio[0]:.0f}x lower at 150 mm/s and {ratio[1]:.1f}x at 300" in text
    # "(0.50 against 0.51 px; 0.34 against 0.18 in render vision)"
    db_g, ext_g = means(geo, "dynamic-broyden"), means(geo, "projective12")
    db_r, ext_r = means(render, "dynamic-broyden"), means(render, "projective12")
    assert f"({db_g[0]:.2f} against {ext_g[0]:.2f} px; {db_r[0]:.2f} against {ext_r[0]:.2f} in render" in text
    # "trails it from 300 mm/s on (1.3-1.8x its mean error)", in either vision
    r = np.r_[np.divide(db_g, ext_g)[1:], np.divide(db_r, ext_r)[1:]]
    assert f"({r.min():.1f}-{r.max():.1f}x its mean error)" in text
    # paper plant: "at most 0.29x" conventional's from 300 mm/s, a lower peak at every speed
    ratio = np.divide(means(plant, "projective12"), means(plant, "conventional"))[1:]
    assert f"(at most {ratio.max():.2f}x)" in text
    for s in SPEEDS:
        assert _mean_max(plant, "projective12", s)[1] < _mean_max(plant, "conventional", s)[1]
    # conventional's growth on the paper plant against the controller before (its geometric
    # means of before, docs/controller_hardware.md, printed to 2 decimals: hence 0.01)
    before = [3.19, 5.03, 8.70, 10.08, 11.33, 12.89]
    grew = np.subtract(means(plant_geo, "conventional"), before)
    lo, hi = re.search(r"grew by (\d\.\d+)-(\d\.\d+) px against the controller before", text).groups()
    assert abs(float(lo) - grew.min()) <= 0.01 and abs(float(hi) - grew.max()) <= 0.01, grew


def test_hardware_md_figures_of_the_paper_plant_geometric():
    """docs/hardware.md: conventional 12.89 -> 14.05 px at 1200 mm/s and extended's ratio
    against the older conventional, from ``docs/table1_plant_paper_geometric``."""
    doc, _ = _table1_doc("table1_plant_paper_geometric")
    text = " ".join((DOCS / "hardware.md").read_text().split())
    conv = doc["table"]["conventional"]["rows"]["1200"]["mean"]
    ext = doc["table"]["projective12"]["rows"]["1200"]["mean"]
    assert f"12.89 -> {conv:.2f} px geometric" in text
    assert f"at most {ext / 12.89:.2f} ({ext:.2f} / 12.89 at 1200 mm/s)" in text


# --- studies (docs/studies/*/) -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["hardware", "ablation", "envelope", "startup", "startup_heldout", "dynamic_broyden"])
def test_study_report_is_what_its_rows_give(name, tmp_path):
    """``report.md`` is ``write_report`` of the committed rows, word for word (its tables, and the
    code's commit)."""
    folder = DOCS / "studies" / name
    rows = read_rows(folder)
    write_report(load_study(folder / "study.toml"), tmp_path, rows=rows)
    report = (folder / "report.md").read_text()
    assert report == (tmp_path / "report.md").read_text()
    assert provenance_text(rows.values()) in report


def _cells(name: str, metric: str) -> dict:
    """Cell (the study's axes but the seed, as a dict's items) -> the seeds' values of ``metric``."""
    folder = DOCS / "studies" / name
    study, rows = load_study(folder / "study.toml"), read_rows(folder)
    out = defaultdict(list)
    for r in study.runs:
        out[r.cell].append(rows[r.key][metric])
    return out


def test_hardware_md_ablation_table():
    """docs/hardware.md, "Each factor alone": the seeds' mean of the mean error (and of the max)
    per factor, speed and mode, from ``docs/studies/ablation``."""
    mean, peak = _cells("ablation", "mean_error_px"), _cells("ablation", "max_error_px")
    tab = table_after(DOCS / "hardware.md", "and\nthe maxima):")
    variants = list(load_study(DOCS / "studies/ablation/study.toml").variants)
    assert len(tab) - 1 == len(variants)

    def cell(d, variant, speed, mode):
        return float(np.mean(d[(("speed", speed), ("mode", mode), ("variant", variant))]))

    for row, variant in zip(tab[1:], variants):
        want = [cell(mean, variant, s, m) for s in (300, 1200) for m in ("extended", "conventional", "dynamic-broyden")]
        for c, v in zip(row[1:7], want):
            assert_numbers(c, [v], f"ablation {variant}")
        assert_numbers(
            row[7], [cell(peak, variant, 1200, "extended"), cell(peak, variant, 1200, "conventional")], variant
        )


def test_readme_figures_of_the_hardware_study():
    """README: extended 0.38x conventional with no lag and the told delay, 0.60x at 50 ms of lag
    and 100 ms of true delay, dynamic Broyden 0.72x there (all speeds pooled); no run lost."""
    mean = _cells("hardware", "mean_error_px")

    def pooled(lag, delay, mode):
        return np.mean(
            [
                v
                for c, vs in mean.items()
                if c[:2] == (("servo_lag", lag), ("plant_delay", delay)) and c[3] == ("mode", mode)
                for v in vs
            ]
        )

    text = " ".join(README.read_text().split())
    ext0 = pooled(0, 33, "extended") / pooled(0, 33, "conventional")
    ext = pooled(50, 100, "extended") / pooled(50, 100, "conventional")
    db = pooled(50, 100, "dynamic-broyden") / pooled(50, 100, "conventional")
    assert f"{ext0:.2f}x conventional's error with no lag" in text
    assert f"{ext:.2f}x at 50 ms of lag and 100 ms of true delay" in text
    assert f"dynamic Broyden {db:.2f}x there" in text
    assert not any(r["failed"] for r in read_rows(DOCS / "studies/hardware").values())


def test_envelope_figures():
    """README: extended's mean over conventional's in each envelope cell spans 0.10-0.87, no run
    lost; docs/hardware.md: the exploration's length at each noise (32 ticks at 0 px, up to 77 at
    0.5, 122 at 1, 302 at 2; 122-302 at 2 px)."""
    mean = _cells("envelope", "mean_error_px")
    ratios = []
    for c, vs in mean.items():
        if ("mode", "extended") in c:
            conv = tuple(("mode", "conventional") if k == "mode" else (k, v) for k, v in c)
            ratios.append(np.mean(vs) / np.mean(mean[conv]))
    readme = " ".join(README.read_text().split())
    assert f"ratio of the means {min(ratios):.2f}-{max(ratios):.2f}, no run lost" in readme
    rows = read_rows(DOCS / "studies/envelope").values()
    assert not any(r["failed"] for r in rows)
    ticks = defaultdict(list)
    for r in rows:
        if r["mode"] == "extended":
            ticks[r["noise_px"]].append(r["exploration_ticks"])
    hw = " ".join((DOCS / "hardware.md").read_text().split())
    assert set(ticks[0.0]) == {32}
    assert f"up to {max(ticks[0.5])} at 0.5 px, {max(ticks[1.0])} at 1 px and {max(ticks[2.0])} (10 s) at 2 px" in hw
    dt = 1 / 30
    lo, hi = min(ticks[2.0]), max(ticks[2.0])
    assert f"2 px: {lo}-{hi} ticks, {lo * dt:.0f}-{hi * dt:.0f} s" in hw


# --- start-up (docs/studies/startup/*.json) --------------------------------------------------------


def _study_rows(name: str) -> list[tuple[dict, dict]]:
    """``[(cell, row)]`` of the committed study ``docs/studies/NAME`` (its study.toml places each row)."""
    folder = DOCS / "studies" / name
    study = load_study(folder / "study.toml")
    rows = read_rows(folder)
    return [(dict(r.cell), rows[r.key]) for r in study.runs]


def _not_lost(cells) -> dict:
    out = defaultdict(int)
    for cell, r in cells:
        out[(cell["variant"], cell["vision"], float(cell["noise"]))] += bool(r["started"] and not r["lost"])
    return out


STARTUP = _study_rows("startup")
NOISES = (0.3, 1.0, 2.0, 3.0)
SCENE_VISION = [("default", "render"), ("default", "geometric"), ("paper", "render"), ("paper", "geometric")]


def test_calibration_md_startup_table_now():
    """docs/calibration.md's last start-up table: not lost of 20, from the start-up study's rows."""
    count = _not_lost(STARTUP)
    assert all(r["started"] for _, r in STARTUP) and len(STARTUP) == 320
    tab = table_after(DOCS / "calibration.md", "every start-up goal is met\n(`docs/studies/startup/report.md`; the")
    assert [tuple(r[:2]) for r in tab[1:]] == SCENE_VISION
    for row in tab[1:]:
        assert [int(c) for c in row[2:]] == [count[(row[0], row[1], n)] for n in NOISES], row


def test_hardware_md_startup_table():
    """docs/hardware.md, Start-up: the counts outside the brackets from the start-up study's rows
    (those in them are of an older controller, docs/calibration.md, not committed)."""
    count = _not_lost(STARTUP)
    tab = table_after(DOCS / "hardware.md", "(`docs/controller_hardware.md` Sec. 3) in brackets:")
    assert [(r[0].split()[0], r[1]) for r in tab[1:]] == SCENE_VISION
    for row in tab[1:]:
        now = [int(printed(c)[0]) for c in row[2:]]
        assert now == [count[(row[0].split()[0], row[1], n)] for n in NOISES], row


def test_hardware_md_heldout_startup_table():
    """docs/hardware.md: the held-out seeds 20-59, not lost of 40 and the median posture [rad]
    (the report's mean in brackets), before and now, from the held-out study's rows."""
    cells = _study_rows("startup_heldout")
    tab = table_after(DOCS / "hardware.md", "| posture pull |")
    variants = sorted({c["variant"] for c, _ in cells}, key=lambda v: "now" in v or "after" in v)
    assert len(variants) == 2 and len(tab) == 3
    for row, name in zip(tab[1:], variants):
        want = []
        for noise in (2.0, 3.0):
            rs = [r for c, r in cells if c["variant"] == name and float(c["noise"]) == noise]
            assert len(rs) == 40
            posture = [r["posture_offset_rad"] for r in rs]
            want += [sum(1 for r in rs if r["started"] and not r["lost"]), float(np.median(posture)), np.mean(posture)]
        assert_numbers(" ".join(row[1:]), want, f"heldout {name}")


# --- faults (docs/faults.json) -----------------------------------------------------------------------


def test_faults_md_table():
    """docs/faults.md: each fault's speed fraction, guard count, error before / peak and recovery,
    from ``docs/faults.json`` (``python -m avs_viz.experiments.faults --vision render --json``)."""
    data = json.loads((DOCS / "faults.json").read_text())
    tab = table_after(DOCS / "faults.md", "extended AVS, seed 0")
    assert [r[0] for r in tab[1:]] == [f["name"] for f in data["faults"]]
    for row, f in zip(tab[1:], data["faults"]):
        assert row[1] == "; ".join(f["notices"]), f["name"]
        pct = re.search(r"at most (\d+) %", row[2]).group(1)
        assert int(pct) == round(100 * f["max_speed_frac"]), f["name"]
        assert f["finite"] and f["past_limit_ticks"] == 0 and f["over_speed_ticks"] == 0
        assert_numbers(row[3], [f["baseline_px"], f["peak_px"]], f["name"])
        if f["rejected_after_s"] is not None:
            assert_numbers(row[4], [f["rejected_after_s"], f["rejected_after_s"] * 30], f["name"])
        else:
            assert_numbers(row[4], [f["recovery_s"]], f["name"])
    clipped = re.search(r"the guard clipped (\d+) of (\d+) ticks", tab[1][2]).groups()
    assert [int(v) for v in clipped] == [data["faults"][0]["guard_clipped_ticks"], data["faults"][0]["ticks"]]


def test_readme_jacobian_figures():
    """README: the Jacobian estimates' mean relative error in the render Table 1 (``docs/table1``):
    conventional 0.27 at 150 mm/s and 0.43 at 1200 against 0.02-0.04 for extended (projective12,
    every speed); dynamic Broyden 0.16 at 900 and 0.20 at 1200 against extended's 0.03-0.04."""
    doc, _ = _table1_doc("table1")
    jac = defaultdict(list)
    for r in doc["runs"]:
        jac[(r["controller"], int(r["speed_mm_s"]))].append(r["jacobian_rel_error"])
    m = {k: float(np.mean(v)) for k, v in jac.items()}
    ext = [m[("projective12", s)] for s in SPEEDS]
    text = " ".join(README.read_text().split())
    conv = f"relative error {m[('conventional', 150)]:.2f} at 150 mm/s, {m[('conventional', 1200)]:.2f} at 1200"
    assert f"{conv}, against {min(ext):.2f}-{max(ext):.2f} for extended" in text
    db = f"{m[('dynamic-broyden', 900)]:.2f} at 900 mm/s and {m[('dynamic-broyden', 1200)]:.2f} at 1200"
    ext = [m[("projective12", s)] for s in (900, 1200)]
    assert f"its mean relative error is {db} in render vision, against {ext[0]:.2f}-{ext[1]:.2f} for extended" in text


def test_hardware_md_envelope_peaks_and_jacobians():
    """docs/hardware.md, envelope: the cells (of 18 per noise) where extended's largest error of
    any seed exceeds conventional's, and the median relative Jacobian error at each noise."""
    folder = DOCS / "studies/envelope"
    study, rows = load_study(folder / "study.toml"), read_rows(folder)
    cells = defaultdict(lambda: defaultdict(list))
    for r in study.runs:
        c = dict(r.cell)
        cells[(c["noise"], c["servo_lag"], c["plant_delay"], c["speed"])][c["mode"]].append(rows[r.key])
    text = " ".join((DOCS / "hardware.md").read_text().split())
    worse, jac = {}, {}
    for noise in (0.0, 0.5, 1.0, 2.0):
        mine = [v for k, v in cells.items() if k[0] == noise]
        assert len(mine) == 18
        worse[noise] = sum(
            max(r["max_error_px"] for r in c["extended"]) > max(r["max_error_px"] for r in c["conventional"])
            for c in mine
        )
        jac[noise] = {
            m: float(np.median([r["jacobian_rel_error"] for c in mine for r in c[m]]))
            for m in ("conventional", "extended")
        }
    assert worse[0.0] == 0
    claim = (
        f"exceeds conventional's in {worse[0.5]} of 18 cells at 0.5 px, {worse[1.0]} of 18 at 1 px and all 18 at 2 px"
    )
    assert claim in text and worse[2.0] == 18
    for mode in ("conventional", "extended"):
        figures = " / ".join(f"{jac[n][mode]:.2f}" for n in (0.0, 0.5, 1.0, 2.0))
        assert f"{mode} {figures}" in text, (mode, figures)


def test_controller_hardware_md_figures_of_the_committed_tables():
    """docs/controller_hardware.md, "Measured with Sec. 3": the figures it quotes of the
    committed envelope, paper-plant Table 1 and studies."""
    text = " ".join((DOCS / "controller_hardware.md").read_text().split())
    mean = _cells("envelope", "mean_error_px")
    ratios = [
        np.mean(vs) / np.mean(mean[tuple(("mode", "conventional") if k == "mode" else (k, v) for k, v in c)])
        for c, vs in mean.items()
        if ("mode", "extended") in c
    ]
    assert len(ratios) == 72 and max(ratios) < 1
    assert f"in all 72 cells (ratio {min(ratios):.2f}-{max(ratios):.2f}), no run lost by either" in text
    doc, _ = _table1_doc("table1_plant_paper")
    ext = [_mean_max(doc, "projective12", s)[0] for s in SPEEDS]
    conv = [_mean_max(doc, "conventional", s)[0] for s in SPEEDS]
    assert "extended " + " / ".join(f"{v:.2f}" for v in ext) + " px at 150-1200 mm/s" in text
    assert f"at most {max(np.divide(ext, conv)[1:]):.2f}x conventional's" in text
    for name in ("hardware", "ablation", "envelope"):
        assert not any(r["failed"] for r in read_rows(DOCS / "studies" / name).values()), name


FIG10_QUOTES = (
    # (the JSON made with the figure, its world, the README's words from .. to, the quotes and their runs)
    (
        "fig10.json",
        "kinematic",
        ("## The paper's Fig. 10", "In the MuJoCo world (`--world mujoco`"),
        {
            "conventional 10.77 px": "conventional AVS",
            "extended 2.88 px": "extended AVS (ours)",
            "conventional 12.88 px": "conventional AVS, as published",
            "(145 px mean)": "extended AVS, as published",
        },
    ),
    (
        "fig10_mujoco.json",
        "mujoco",
        ("In the MuJoCo world (`--world mujoco`", "## Studies"),
        {
            "conventional 10.36 px": "conventional AVS",
            "extended 2.45 px": "extended AVS (ours)",
            "conventional 10.80 px": "conventional AVS, as published",
            "(86.3 px mean)": "extended AVS, as published",
        },
    ),
)


@pytest.mark.parametrize("name, world, bounds, quotes", FIG10_QUOTES, ids=[q[0] for q in FIG10_QUOTES])
def test_the_readmes_fig10_figures_are_the_committed_runs(name, world, bounds, quotes):
    """README's Fig. 10 section quotes docs/fig10*.json (made with the figure): in each world the
    published extended AVS loses the target, the published conventional and ours do not."""
    doc = json.loads((ROOT / "docs" / name).read_text())
    runs = doc["runs"]
    assert doc["settings"]["world"] == world and doc["settings"]["plant"] == "paper"
    text = README.read_text()
    section = " ".join(text[text.index(bounds[0]) : text.index(bounds[1])].split())
    for words, run in quotes.items():
        assert words in section, words
        value = runs[run]["mean_error_px"]
        assert agrees(re.findall(r"[\d.]+", words)[-1], value), (words, value)
    assert runs["extended AVS, as published"]["lost"] and not runs["extended AVS (ours)"]["lost"]
    assert not runs["conventional AVS, as published"]["lost"]


def test_the_readmes_mujoco_figures_are_the_committed_table():
    """README's MuJoCo section: no run lost, and the ratios it quotes, from table1.json."""
    doc = json.loads((DOCS / "table1_mujoco_geometric" / "table1.json").read_text())
    kin = json.loads((DOCS / "table1_geometric" / "table1.json").read_text())
    assert doc["settings"]["world"] == "mujoco" and all(not r["failed"] for r in doc["runs"])
    text = " ".join(README.read_text().split())

    def ratio(d, speed):
        rows = d["table"]
        return rows["projective12"]["rows"][speed]["mean"] / rows["conventional"]["rows"][speed]["mean"]

    render = json.loads((DOCS / "table1_mujoco" / "table1.json").read_text())
    kin_render = json.loads((DOCS / "table1" / "table1.json").read_text())
    assert render["settings"]["world"] == "mujoco" and all(not r["failed"] for r in render["runs"])
    rows = render["table"]
    for speed in ("150", "300", "600", "750", "900", "1200"):
        ext, conv = rows["projective12"]["rows"][speed], rows["conventional"]["rows"][speed]
        assert ext["max"] < conv["max"] and rows["dynamic-broyden"]["rows"][speed]["mean"] < conv["mean"]
    for words, value in (
        ("0.17x conventional's mean at 300 mm/s", ratio(render, "300")),
        ("0.50x at 900", ratio(render, "900")),
        ("0.64x at 1200 mm/s", ratio(render, "1200")),
        ("(our world's render table: 0.60x)", ratio(kin_render, "1200")),
        ("0.21x at 300 mm/s", ratio(doc, "300")),
        ("0.65x at 1200 mm/s", ratio(doc, "1200")),
        ("(0.60x in our own world's geometric table)", ratio(kin, "1200")),
    ):
        assert words in text and agrees(re.search(r"(\d+\.\d+)x", words).group(1), value), (words, value)
    assert "no run lost in either" in text


def _paired(a: str, b: str, ctrl: str, speed: float) -> tuple[float, float, float]:
    """Table 1 folder ``a``'s mean error minus ``b``'s for one controller and speed, paired by
    seed: the mean over seeds and its 95 % t interval."""
    from avs_viz.experiments.stats import interval

    def by_seed(name):
        runs = json.loads((DOCS / name / "table1.json").read_text())["runs"]
        return {r["seed"]: r["mean_error_px"] for r in runs if r["controller"] == ctrl and r["speed_mm_s"] == speed}

    x, y = by_seed(a), by_seed(b)
    assert sorted(x) == sorted(y) == [0, 1, 2], (a, b, ctrl, speed)
    return interval([x[s] - y[s] for s in x])


def test_mujoco_md_where_the_worlds_disagree_is_the_committed_runs():
    """docs/mujoco.md, "Table 1 in MuJoCo": the paired MuJoCo-minus-ours table, the lag study's
    figures and the leads, from the committed tables and docs/studies/mujoco_gap."""
    path = DOCS / "mujoco.md"
    table = table_after(path, "Paired by seed, MuJoCo's mean error minus our")
    ctrls = {"conventional": "conventional", "extended, projective, 12": "projective12"}
    ctrls["dynamic Broyden"] = "dynamic-broyden"
    cols = (("table1_mujoco", "table1", 300.0), ("table1_mujoco", "table1", 1200.0))
    cols += (("table1_mujoco_geometric", "table1_geometric", 1200.0),)
    assert [row[0] for row in table[1:]] == list(ctrls)
    for row in table[1:]:
        for cell, (a, b, speed) in zip(row[1:], cols):
            m, lo, hi = _paired(a, b, ctrls[row[0]], speed)
            assert lo > 0, (row[0], a, speed)  # "every interval excludes zero"
            assert_numbers(cell, (m, lo, hi), f"{row[0]} {a} {speed}")
    text = " ".join(path.read_text().split())
    cell = defaultdict(list)
    for r in read_rows(DOCS / "studies" / "mujoco_gap").values():
        c = r["config"]
        cell[(c["controller.mode"], r["speed_mm_s"], c["world.servo_tau_s"])].append(r["mean_error_px"])
    conv0, conv1, ext0, ext1 = (
        np.mean(cell[(m, 1200.0, lag)]) for m in ("conventional", "extended") for lag in (0.0, 0.0072)
    )
    mj = json.loads((DOCS / "table1_mujoco" / "table1.json").read_text())["table"]
    kin = json.loads((DOCS / "table1" / "table1.json").read_text())["table"]
    mj_c, mj_e = (mj[k]["rows"]["1200"]["mean"] for k in ("conventional", "projective12"))
    kin_c, kin_e = (kin[k]["rows"]["1200"]["mean"] for k in ("conventional", "projective12"))
    # with no lag the study's cells are Table 1's (render reruns here differ by < 2e-4 px)
    assert conv0 == pytest.approx(kin_c, abs=1e-3) and ext0 == pytest.approx(kin_e, abs=1e-3)
    quotes = {
        f"conventional {conv0:.2f} -> {conv1:.2f} px": None,
        f"extended {ext0:.2f} -> {ext1:.2f} px at 1200 mm/s": None,
        f"the ratio {ext0 / conv0:.2f}x -> {ext1 / conv1:.2f}x (MuJoCo {mj_e / mj_c:.2f}x)": None,
        f"conventional +{conv1 - conv0:.2f} of +{mj_c - kin_c:.2f} px": None,
        f"extended +{ext1 - ext0:.2f} of +{mj_e - kin_e:.2f}": None,
        f"({kin_c - kin_e:.2f} px ours, {mj_c - mj_e:.2f} px MuJoCo's)": None,
    }
    for words in quotes:
        assert words in text, words
    # "about half" of the extra error and of the ratio's rise
    for share in ((conv1 - conv0) / (mj_c - kin_c), (ext1 - ext0) / (mj_e - kin_e)):
        assert 0.35 < share < 0.65
    assert 0.35 < (ext1 / conv1 - ext0 / conv0) / (mj_e / mj_c - kin_e / kin_c) < 0.65


def test_the_mujoco_paper_plant_figures_are_the_committed_table():
    """README and docs/mujoco.md quote docs/table1_mujoco_paper beside our paper-plant table."""
    mj = json.loads((DOCS / "table1_mujoco_paper" / "table1.json").read_text())
    ours = json.loads((DOCS / "table1_plant_paper" / "table1.json").read_text())
    assert mj["settings"]["world"] == "mujoco" and mj["settings"]["plant"] == "paper"
    assert len(mj["runs"]) == 72 and not any(r["failed"] for r in mj["runs"])  # "no run lost"

    def ratio(d, speed):
        t = d["table"]
        return t["projective12"]["rows"][speed]["mean"] / t["conventional"]["rows"][speed]["mean"]

    rows = mj["table"]
    for speed in ("150", "300", "600", "750", "900", "1200"):
        ext, conv = rows["projective12"]["rows"][speed], rows["conventional"]["rows"][speed]
        assert ext["max"] < conv["max"] and rows["dynamic-broyden"]["rows"][speed]["mean"] < conv["mean"]
    peaks = [rows["projective12"]["rows"][s]["max"] for s in ("150", "300", "600", "750", "900", "1200")]
    quotes = (
        f"errs {ratio(mj, '300'):.2f}x conventional's mean at 300 mm/s and {ratio(mj, '1200'):.2f}x at 1200",
        f"table: {ratio(ours, '300'):.2f}x and {ratio(ours, '1200'):.2f}x)",
    )
    for path in (README, DOCS / "mujoco.md"):
        text = " ".join(path.read_text().split())
        for words in quotes:
            assert words in text, (path.name, words)
    text = " ".join((DOCS / "mujoco.md").read_text().split())
    assert f"its peak ({min(peaks):.1f}-{max(peaks):.1f} px)" in text
    assert f"took {round(sum(r['wall_s'] for r in mj['runs']))} s" in text
