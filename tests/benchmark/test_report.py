"""The report's content is built once (report_blocks) and written as Markdown and HTML."""

import re
from html import unescape

from dad3dheads.benchmark.report import Heading, Table, html, markdown, report_blocks
from dad3dheads.benchmark.score import BenchmarkResult

MS = ("nme_reprojection", "z5_accuracy")


def _result(attributes=True, malformed=()):
    row = {"nme_reprojection": 1.5, "z5_accuracy": None}
    return BenchmarkResult(
        overall=dict(row),
        subsets={k: {"samples": 1, **row} for k in ("pose", "expression", "occlusions")},
        attributes={"pose": {"front": {"samples": 2, **row}}} if attributes else {},
        counts={"scored": 2, "ground_truth": 3, "missing": 1, "malformed": len(malformed)},
        missing=["a<1>"],
        malformed=[{"error": e} for e in malformed],
        zn_curve={"1": 0.25, "5": 0.5},
        settings={"topology": "open", "zn_mode": "official"},
        unknown=[],
    )


def test_markdown_layout():
    md = markdown(_result())
    assert md.startswith("# DAD-3DHeads benchmark\n\nTopology `open`, Z_n mode `official`; ")
    assert "| NME | 1.5000 | 1.5000 | 1.5000 | 1.5000 |\n" in md
    assert "| Z5 accuracy | n/a |" in md
    assert "### pose\n\n| value | samples | NME | Z5 accuracy |\n|---|---|---|---|\n" in md
    assert "| front | 2 | 1.5000 | n/a |\n\n## Z_n accuracy versus n\n" in md
    assert md.endswith("## Missing predictions\n\na<1>\n\n")
    # without attribute tables the Z_n heading follows the overall table directly
    assert "| samples | 2 | 1 | 1 | 1 |\n## Z_n accuracy" in markdown(_result(attributes=False))
    assert "## Malformed predictions\n\n- bad one\n\n" in markdown(_result(malformed=["bad one"]))


def test_html_has_the_markdown_sections_and_cells():
    res = _result(malformed=["bad <entry>"])
    page = html(res, top_level=2)
    headings = [b.text for b in report_blocks(res) if isinstance(b, Heading)]
    found = re.findall(r"<h[2-4]>([^<]*)</h[2-4]>", page)
    assert [unescape(h) for h in found] == headings
    assert page.startswith("<h2>DAD-3DHeads benchmark</h2>")
    assert "<h4>pose</h4>" in page  # level 3 shifted by one, at most h4
    assert "<p>Topology <code>open</code>, Z_n mode <code>official</code>; " in page
    assert "<li>bad &lt;entry&gt;</li>" in page and "<p>a&lt;1&gt;</p>" in page
    tables = [b for b in report_blocks(res) if isinstance(b, Table)]
    assert page.count("<table>") == len(tables) == 3
    for t in tables:  # every row, cell by cell (these cells need no escaping)
        for row in t.rows:
            assert "<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" in page


def test_settings_keep_the_n_asked_for_with_the_zn_curve():
    """The Z_n curve's own n values must not replace the n of the headline Z_n."""
    from dad3dheads.benchmark import score
    from tests.benchmark.test_benchmark import make_gt, perfect
    from tests.helpers import open_topology

    topo = open_topology()
    gt = make_gt(2, seed=3)
    res = score(gt, {g.id: perfect(g, topo) for g in gt}, topo, n=5, zn_curve=True)
    assert res.settings["n"] == 5 and "z5_accuracy" in res.overall
    assert set(res.zn_curve) == {"1", "2", "5", "10", "20", "50"}
