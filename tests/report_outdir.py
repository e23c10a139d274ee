"""One real exported run shared by the report and sheet tests (made once per session), and the
parser of report.html those tests read it with."""

from __future__ import annotations

import functools
import json
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import freeseg_cad as fs


@functools.cache
def exported_run():
    """(OUTDIR, result, manifest dict) of the 20 mm bumps part at a 1 mm pitch, with tool paths.

    Not simulated (the report tests give their manifests the verification they test)."""
    pts = fs.sample_points(fs.workpiece("bumps", 20.0), pitch_mm=1.0, seed=2)
    res = fs.segment(pts, toolpaths=True)
    out = res.export(Path(tempfile.mkdtemp(prefix="freeseg-report-test-")) / "out", verify=False)
    return out, res, json.loads((out / "manifest.json").read_text())


class Page(HTMLParser):
    """The parts of report.html the tests look at.

    ``cells``: every element with a ``data-key`` (its attributes and text); ``links``: every
    ``href``; ``ids``: every ``id``; ``headers``: every ``<th>`` as (text, title).
    """

    def __init__(self):
        super().__init__()
        self.images, self.links, self.headers, self.cells, self.ids = [], [], [], [], set()
        self.text = []
        self._open: list = []  # (tag, record or None)
        self._th = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.images.append(a.get("src"))
        elif tag == "a":
            self.links.append(a.get("href"))
        elif tag == "th":
            self._th = ["", a.get("title")]
        if tag in ("img", "br", "meta"):
            return
        rec = None
        if "data-key" in a:
            rec = {"key": a["data-key"], "value": a.get("data-value"), "text": "", "attrs": a, "tag": tag}
            self.cells.append(rec)
        self._open.append((tag, rec))

    def handle_endtag(self, tag):
        if tag == "th" and self._th is not None:
            self.headers.append(tuple(self._th))
            self._th = None
        while self._open:
            t, _ = self._open.pop()
            if t == tag:
                break

    def handle_data(self, data):
        self.text.append(data)
        for _, rec in self._open:
            if rec is not None:
                rec["text"] += data
        if self._th is not None:
            self._th[0] += data


def page(path: Path) -> Page:
    p = Page()
    p.feed(Path(path).read_text(encoding="utf-8"))
    return p
