"""HTML building blocks of ``report.html``: cells, tables with explained columns, the page frame.

Every number cell carries the exact manifest value it shows (``data-key``: the manifest key,
``data-value``: the value as JSON gives it) so that a test, or a script, can check the page
against ``manifest.json``. Every column header has a ``title`` (its tooltip) and every table a
"What the columns mean" list made from the same text.

Times are shown in one unit: minutes, and seconds where under a minute (:func:`minutes_text`);
the cells keep the manifest's seconds in ``data-value`` (``data-unit="s"``).
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

from .sheet import PURITY_FLAG  # one threshold for the page and the sheet

__all__ = [
    "Column",
    "minutes_text",
    "num_cell",
    "none_cell",
    "time_cell",
    "text_cell",
    "html_cell",
    "table",
    "link",
    "page",
    "esc",
    "is_num",
    "PURITY_FLAG",
]

DASH = "—"  # a value that means "none" (no concave radius, no rest area)
BLANK = "–"  # a value that is not known


def esc(x) -> str:
    return html.escape("" if x is None else str(x))


def is_num(x) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def minutes_text(seconds) -> str:
    """A duration as the report shows it: ``"3.63 s"`` under a minute, ``"10.6 min"`` above.

    Three significant digits; ``"–"`` for a missing or non-finite value.

    >>> minutes_text(3.626), minutes_text(634.1), minutes_text(2278.95), minutes_text(None)
    ('3.63 s', '10.6 min', '38 min', '–')
    """
    if not is_num(seconds):
        return BLANK
    s = float(seconds)
    if abs(s) < 60.0:
        return f"{s:.3g} s"
    m = s / 60.0
    return f"{m:.3g} min" if abs(m) < 1000.0 else f"{m:.0f} min"


def _shown(value: float, digits: int) -> str:
    return f"{value:.{digits}g}" if abs(value) >= 1e-3 or value == 0 else f"{value:.3e}"


def _attrs(key: str, value, extra: dict | None = None) -> str:
    a = {
        "data-key": key,
        **({"data-value": "" if value is None else repr(value)} if key else {}),
        **(extra or {}),
    }
    return "".join(f' {k}="{esc(v)}"' for k, v in a.items() if v is not None)


def num_cell(
    value,
    key: str = "",
    *,
    digits: int = 4,
    scale: float = 1.0,
    pct: bool = False,
    title: str | None = None,
    flag: bool = False,
    none: str = BLANK,
) -> str:
    """A right-aligned number: ``value * scale`` shown to ``digits`` significant digits (``pct``:
    as a percentage with ``digits - 2`` decimals); ``none`` where ``value`` is not a number.

    ``flag`` marks the cell (``class="num flag"``, a ⚠ before the number) and ``title`` is its
    tooltip (say why it is flagged).
    """
    cls = "num flag" if flag else "num"
    if not is_num(value):
        return f'<td class="{cls}"{_attrs(key, None, {"title": title})}>{esc(none)}</td>'
    shown = value * (100.0 if pct else scale)
    if pct:
        text = f"{shown:.{max(digits - 2, 1)}f} %"
    elif isinstance(value, int) and scale == 1.0:
        text = f"{value:d}"
    else:
        text = _shown(shown, digits)
    mark = "⚠ " if flag else ""
    sc = 100.0 if pct else scale
    extra = {"title": title, "data-scale": None if sc == 1.0 else repr(sc)}
    return f'<td class="{cls}"{_attrs(key, value, extra)}>{mark}{text}</td>'


def none_cell(value, key: str = "", *, title: str | None = None) -> str:
    """A "—" cell: the manifest's value (kept in ``data-value``) means "none" here (``data-none``)."""
    v = value if is_num(value) else None
    return f'<td class="num"{_attrs(key, v, {"data-none": "1", "title": title})}>{DASH}</td>'


def time_cell(seconds, key: str = "") -> str:
    """A duration (the manifest's seconds) shown by :func:`minutes_text`."""
    v = seconds if is_num(seconds) else None
    return f'<td class="num"{_attrs(key, v, {"data-unit": "s"})}>{esc(minutes_text(v))}</td>'


def text_cell(value, key: str = "", *, title: str | None = None) -> str:
    extra = {"data-key": key or None, "title": title}
    a = "".join(f' {k}="{esc(v)}"' for k, v in extra.items() if v is not None)
    return f"<td{a}>{esc(value)}</td>"


def html_cell(inner: str, *, cls: str | None = None, title: str | None = None) -> str:
    """A cell of ready HTML (links, swatches)."""
    extra = {"class": cls, "title": title}
    a = "".join(f' {k}="{esc(v)}"' for k, v in extra.items() if v is not None)
    return f"<td{a}>{inner}</td>"


def link(href: str, text: str, *, title: str | None = None) -> str:
    t = f' title="{esc(title)}"' if title else ""
    return f'<a href="{esc(href)}"{t}>{esc(text)}</a>'


@dataclass(frozen=True)
class Column:
    """A table column: its header (with the unit) and what it means (the header's tooltip)."""

    header: str
    help: str


def _id(i: str) -> str:
    return f' id="{esc(i)}"' if i else ""


def table(
    columns: list[Column],
    rows: list[list[str]],
    *,
    cls: str = "",
    row_ids: list[str] | None = None,
    caption: bool = True,
) -> str:
    """A table whose every header explains itself (``title``), and below it the same explanations
    in a collapsed "What the columns mean" list (``caption``)."""
    head = "".join(f'<th title="{esc(c.help)}">{esc(c.header)}</th>' for c in columns)
    ids = row_ids or [""] * len(rows)
    body = "\n".join(f"<tr{_id(i)}>{''.join(r)}</tr>" for i, r in zip(ids, rows, strict=True))
    out = f'<table class="{esc(cls)}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>'
    if caption:
        items = "".join(f"<dt>{esc(c.header)}</dt><dd>{esc(c.help)}</dd>" for c in columns if c.header)
        out += f'<details class="cols"><summary>What the columns mean</summary><dl>{items}</dl></details>'
    return out


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d1d1f;
background:#fafafa}
header{background:#1f2933;color:#fff;padding:18px 32px}
header h1{margin:0 0 4px;font-size:22px;font-weight:600}
header p{margin:0;color:#cbd2d9;font-size:14px}
main{padding:8px 32px 40px;max-width:1500px}
h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #d9dde1;padding-bottom:4px}
table{border-collapse:collapse;font-size:13px;background:#fff;margin:4px 0 4px}
th,td{border:1px solid #d9dde1;padding:3px 8px;white-space:nowrap}
th{white-space:normal;background:#eef1f4;font-weight:600;text-align:left;cursor:help}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.flag{background:#fff3e0;color:#8a4b00;font-weight:600}
tr:target td{background:#fff8c4}
.sw{display:inline-block;width:11px;height:11px;border:1px solid #555;margin-right:5px;vertical-align:-1px}
.kpi{display:flex;gap:14px;flex-wrap:wrap;margin:16px 0}
.kpi div{background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px 14px;min-width:120px}
.kpi b{display:block;font-size:20px}
.kpi span{font-size:12px;color:#52606d}
.kpi div.worse{border-color:#d55e00}
.box{border-radius:6px;padding:10px 16px;margin:14px 0;font-size:14px}
.box ul{margin:6px 0 0;padding-left:20px}
.box li{margin:3px 0}
.warnings{background:#fff8e6;border:1px solid #e69f00}
.pass{background:#e9f6ef;border:1px solid #009e73}
.fail{background:#fdecea;border:1px solid #d55e00}
.untested{background:#f1f3f5;border:1px solid #c0c6cc}
.code{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:12px;color:#52606d}
.files a{margin-right:14px}
dl.facts{display:grid;grid-template-columns:max-content auto;gap:3px 16px;font-size:13px;margin:6px 0}
dl.facts dt{color:#52606d}
dl.facts dd{margin:0}
details.cols{font-size:12px;color:#3e4c59;margin:0 0 10px}
details.cols summary{cursor:pointer;color:#52606d}
details.cols dl{display:grid;grid-template-columns:max-content auto;gap:2px 14px;margin:6px 0 0 12px}
details.cols dt{font-weight:600}
details.cols dd{margin:0}
.plots{display:grid;grid-template-columns:repeat(auto-fill,minmax(520px,1fr));gap:18px}
figure{margin:0;background:#fff;border:1px solid #d9dde1;border-radius:6px;padding:8px}
figure img{width:100%;height:auto}
figcaption{font-size:13px;color:#3e4c59;margin-top:4px}
.note{font-size:12px;color:#616e7c}
"""


def page(title: str, subtitle: str, body: list[str]) -> str:
    """The whole document: head, the dark header with ``title`` and ``subtitle``, then ``body``."""
    return (
        "\n".join(
            [
                "<!DOCTYPE html>",
                '<html lang="en"><head><meta charset="utf-8">',
                '<meta name="viewport" content="width=device-width, initial-scale=1">',
                f"<title>{esc(title)}</title><style>{CSS}</style></head><body>",
                f"<header><h1>{esc(title)}</h1><p>{esc(subtitle)}</p></header><main>",
                *body,
                "</main></body></html>",
            ]
        )
        + "\n"
    )
