"""ISO 10303-21 (STEP Part 21) text: literals, and CAx-IF user-defined attributes appended to a file.

No OpenCascade here: these functions work on the text OpenCascade's writer made. OCP 7.9's
``STEPCAFControl_Writer`` has no metadata mode, so :func:`append_attributes` adds, per product,
the entities of the CAx-IF recommended practice for user-defined attributes, the structure
OpenCascade 8's writer emits and 7.9's ``STEPCAFControl_Reader`` reads in metadata mode into
``TDataStd_NamedData`` on the product's label (``fillAttributes``: keyed by the
PROPERTY_DEFINITION's name; REAL_, INTEGER_ and DESCRIPTIVE_REPRESENTATION_ITEMs come back as
reals, integers and strings)::

    #31 = PROPERTY_DEFINITION('feed_mm_min','user defined attribute',#5);
    #32 = GENERAL_PROPERTY('','feed_mm_min','');
    #33 = GENERAL_PROPERTY_ASSOCIATION('','',#32,#31);
    #34 = PROPERTY_DEFINITION_REPRESENTATION(#31,#35);
    #35 = REPRESENTATION('feed_mm_min',(#36),#292);
    #36 = REAL_REPRESENTATION_ITEM('feed_mm_min',1250.5);

(``#5`` the product's PRODUCT_DEFINITION, ``#292`` the geometric context of its shape
representation). All entities of a file are added in one pass with fresh ids, a text operation far
cheaper than adding them through the OCP binding (figures: docs/benchmarks.md).

Entities are found without reading the whole file from Python (a file holds up to a few hundred
thousand entities, its surfaces' poles): the products by ``str.find`` of their type names, the
entities they point at by bisection over the ids, which OpenCascade writes as 1..N in order (with a
full search as the fallback for a file numbered otherwise).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Mapping

from ..errors import ExportError

__all__ = [
    "step_string",
    "step_real",
    "attribute_rows",
    "escape_non_ascii",
    "append_attributes",
    "canonical_order",
    "finish",
    "Part21Index",
]

_INT32 = 2**31 - 1
_NON_PRINTABLE = re.compile(r"[^\x20-\x7e]+")  # escaped in strings we write
_NON_ASCII = re.compile(r"[^\x00-\x7f]+")  # escaped in the file OpenCascade wrote


def _escape_run(match: re.Match) -> str:
    run = match.group(0)
    if all(ord(c) <= 0xFFFF for c in run):
        return "\\X2\\" + "".join(f"{ord(c):04X}" for c in run) + "\\X0\\"
    return "\\X4\\" + "".join(f"{ord(c):08X}" for c in run) + "\\X0\\"


def step_string(text: str) -> str:
    """``text`` as a quoted ISO 10303-21 string literal.

    ``'`` becomes ``''``, ``\\`` becomes ``\\\\``; characters outside printable ASCII (32-126)
    are written as ``\\X2\\hhhh...\\X0\\`` (UCS-2) or ``\\X4\\hhhhhhhh...\\X0\\`` (beyond the BMP).

    >>> step_string("it's Ø 3")
    "'it''s \\\\X2\\\\00D8\\\\X0\\\\ 3'"
    """
    quoted = text.replace("\\", "\\\\").replace("'", "''")
    return "'" + _NON_PRINTABLE.sub(_escape_run, quoted) + "'"


def step_real(value: float) -> str:
    """A finite float as a Part 21 REAL that parses back to the same double.

    ``repr`` gives the shortest round-trip digits; Part 21 wants a decimal point in the mantissa
    and an upper-case ``E``.

    >>> step_real(1e-05), step_real(1250.5), step_real(-3.0)
    ('1.E-05', '1250.5', '-3.')
    """
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"STEP cannot hold the real {value!r}")
    r = repr(x)
    mant, _, exp = r.partition("e")
    if "." not in mant:
        mant += "."
    elif mant.endswith(".0"):
        mant = mant[:-1]
    return mant + ("E" + exp if exp else "")


def escape_non_ascii(data: bytes) -> str:
    """The file OpenCascade wrote, as ASCII text: raw UTF-8 (7.9 writes names so) as ``\\X2\\``.

    Non-ASCII bytes can only stand in strings, where the escape is what they mean.
    """
    if data.isascii():
        return data.decode("ascii")
    return _NON_ASCII.sub(_escape_run, data.decode("utf-8"))


def attribute_rows(attributes: Mapping[str, object]) -> list[tuple[str, str, str]]:
    """``(key, entity type, value literal)`` per attribute, in the mapping's order.

    Raises
    ------
    ValueError
        An empty or non-string key, a non-finite real, an integer beyond 32 bits.
    TypeError
        A value that is not a str, int or float (``bool`` is refused: say what it means).
    """
    rows = []
    for key, value in attributes.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"attribute keys must be non-empty strings, got {key!r}")
        if isinstance(value, bool) or not isinstance(value, (str, numbers.Real)):
            raise TypeError(f"attribute {key!r}: {type(value).__name__} is not a str, int or float")
        if isinstance(value, str):
            rows.append((key, "DESCRIPTIVE_REPRESENTATION_ITEM", step_string(value)))
        elif isinstance(value, numbers.Integral):
            if abs(int(value)) > _INT32:
                raise ValueError(f"attribute {key!r}: {value} does not fit STEP's 32-bit INTEGER")
            rows.append((key, "INTEGER_REPRESENTATION_ITEM", str(int(value))))
        else:
            if not math.isfinite(float(value)):
                raise ValueError(f"attribute {key!r}: {value!r} is not finite")
            rows.append((key, "REAL_REPRESENTATION_ITEM", step_real(value)))
    return rows


def _attribute_entities(
    rows: list[tuple[str, str, str]],
    pd_id: int,
    ctx_id: int,
    first_id: int,
) -> list[str]:
    """The CAx-IF entities of one product's attributes as DATA-section lines, ids from ``first_id``."""
    lines = []
    n = first_id
    for key, item, literal in rows:
        k = step_string(key)
        pd, gp, gpa, pdr, rep, it = range(n, n + 6)
        n += 6
        lines += [
            f"#{pd} = PROPERTY_DEFINITION({k},'user defined attribute',#{pd_id});",
            f"#{gp} = GENERAL_PROPERTY('',{k},'');",
            f"#{gpa} = GENERAL_PROPERTY_ASSOCIATION('','',#{gp},#{pd});",
            f"#{pdr} = PROPERTY_DEFINITION_REPRESENTATION(#{pd},#{rep});",
            f"#{rep} = REPRESENTATION({k},(#{it}),#{ctx_id});",
            f"#{it} = {item}({k},{literal});",
        ]
    return lines


# An entity instance: "#id = body;" where body may hold quoted strings with ';'.
_ENTITY = re.compile(r"#(\d+)\s*=\s*((?:[^;']|'(?:[^']|'')*')*);")
_START = re.compile(r"\n#(\d+)\s*=")
_QUOTED = re.compile(r"'(?:[^']|'')*'")
_REF = re.compile(r"#(\d+)")
_TYPE = re.compile(r"\s*([A-Z_][A-Z0-9_]*)\s*\(")
_STRING = re.compile(r"'((?:[^']|'')*)'")


def _refs(body: str) -> list[int]:
    """The entity references of a body, in order (none taken from inside strings)."""
    return [int(r) for r in _REF.findall(_QUOTED.sub("''", body))]


class Part21Index:
    """Look up the entities of a Part 21 text's DATA section by id or by type, without a full parse.

    Parameters
    ----------
    text : str
        The whole file.
    """

    def __init__(self, text: str) -> None:
        self.text = text
        start = text.find("\nDATA;")
        if start < 0:
            raise ExportError("the STEP writer made a file without a DATA section")
        end = text.find("ENDSEC;", start)
        if end < 0:
            raise ExportError("the STEP writer made a file whose DATA section is not closed")
        self.start, self.end = start, end
        self.max_id = self._max_id()

    def _max_id(self) -> int:
        """The largest entity id. OpenCascade numbers the entities 1..N in order: when the last
        entity's id equals the number of entity starts (a plain count), that is the answer (and ids
        can be bisected); otherwise every id is read."""
        text, start, end = self.text, self.start, self.end
        tail = text.rfind("\n#", start, end)
        last = _START.match(text, tail) if tail >= 0 else None
        count = text.count("\n#", start, end)  # a wrapped line may start with '#': then not sequential
        self.sequential = last is not None and int(last.group(1)) == count
        if self.sequential:
            return count
        ids = [int(m.group(1)) for m in _START.finditer(text, start, end)]
        if not ids:
            raise ExportError("the STEP writer made an empty DATA section")
        return max(ids)

    def _offset(self, i: int) -> int | None:
        """Offset of ``#i =`` (after its newline), or None."""
        text, lo, hi = self.text, self.start, self.end
        if self.sequential:
            while hi - lo > 2048:
                mid = (lo + hi) // 2
                m = _START.search(text, mid, hi)
                if m is None:
                    hi = mid
                    continue
                k = int(m.group(1))
                if k == i:
                    return m.start() + 1
                if k < i:
                    lo = m.start() + 1
                else:
                    hi = mid + 1
            lo, hi = max(self.start, lo - 1), min(self.end, hi + 2048)
            at = text.find(f"\n#{i} = ", lo, hi)  # as OpenCascade writes it: no regex to compile
            if at >= 0:
                return at + 1
        m = re.compile(rf"\n#{i}\s*=").search(text, lo, hi)
        if m is None and self.sequential:  # numbered 1..N but not in order after all
            m = re.compile(rf"\n#{i}\s*=").search(text, self.start, self.end)
        return None if m is None else m.start() + 1

    def body(self, i: int) -> str:
        """The body of entity ``#i`` (``"TYPE(...)"``), or ``""`` when there is none."""
        off = self._offset(i)
        if off is None:
            return ""
        m = _ENTITY.match(self.text, off)
        return m.group(2) if m else ""

    def of_type(self, name: str) -> list[tuple[int, str]]:
        """``(id, body)`` of every simple entity of type ``name``, in file order."""
        text, key = self.text, f"{name}("
        out = []
        pos = text.find(key, self.start, self.end)
        while pos >= 0:
            line = text.rfind("\n#", self.start, pos)
            m = _ENTITY.match(text, line + 1) if line >= 0 else None
            if m is not None and m.end() > pos:
                t = _TYPE.match(m.group(2))
                if t is not None and t.group(1) == name:
                    out.append((int(m.group(1)), m.group(2)))
            pos = text.find(key, pos + len(key), self.end)
        return out


def product_definitions(index: Part21Index) -> dict[str, int]:
    """Product name -> id of its PRODUCT_DEFINITION (PRODUCT_DEFINITION -> _FORMATION -> PRODUCT)."""
    out: dict[str, int] = {}
    for pd_id, body in index.of_type("PRODUCT_DEFINITION"):
        refs = _refs(body)
        pdf = index.body(refs[0]) if refs else ""
        prod = index.body(_refs(pdf)[-1]) if pdf and _refs(pdf) else ""
        names = _STRING.findall(prod)
        if not prod.startswith("PRODUCT(") or len(names) < 2:
            raise ExportError(f"PRODUCT_DEFINITION #{pd_id} of the written file names no PRODUCT")
        out.setdefault(names[1].replace("''", "'"), pd_id)  # the PRODUCT's name (its second string)
    return out


def _shape_contexts(index: Part21Index) -> dict[int, int]:
    """PRODUCT_DEFINITION id -> the context of its shape representation (SHAPE_DEFINITION_REPRESENTATION
    -> PRODUCT_DEFINITION_SHAPE -> PRODUCT_DEFINITION, and its representation's last reference)."""
    out: dict[int, int] = {}
    for _, body in index.of_type("SHAPE_DEFINITION_REPRESENTATION"):
        refs = _refs(body)
        if len(refs) < 2:
            continue
        pds = _refs(index.body(refs[0]))
        rep = _refs(index.body(refs[1]))
        if pds and rep:
            out.setdefault(pds[-1], rep[-1])
    return out


Edit = tuple[int, int, str]  # replace text[start:end] by the string


def _apply(text: str, edits: list[Edit]) -> str:
    """``text`` with non-overlapping edits made (offsets into ``text``), in one join."""
    out, last = [], 0
    for start, end, new in sorted(edits, key=lambda e: (e[0], e[1])):
        out += [text[last:start], new]
        last = end
    return "".join(out) + text[last:]


def _attribute_edits(text: str, index: Part21Index, rows_by_product: Mapping[str, list]) -> list[Edit]:
    rows_by_product = {k: v for k, v in rows_by_product.items() if v}
    if not rows_by_product:
        return []
    pds = product_definitions(index)
    if len(pds) == 1 and len(rows_by_product) == 1:  # a one-product file: its product, whatever its name
        pds = {next(iter(rows_by_product)): next(iter(pds.values()))}
    contexts = _shape_contexts(index)
    lines: list[str] = []
    n = index.max_id + 1
    for product, rows in rows_by_product.items():
        pd_id = pds.get(product)
        if pd_id is None:
            raise ExportError(f"the written STEP file has no product {product!r} for its attributes")
        ctx = contexts.get(pd_id)
        if ctx is None or not index.body(ctx):
            raise ExportError(f"no shape representation context for product {product!r} in the written file")
        lines += _attribute_entities(rows, pd_id, ctx, n)
        n += 6 * len(rows)
    return [(index.end, index.end, "\n".join(lines) + "\n")]


def append_attributes(text: str, rows_by_product: Mapping[str, list[tuple[str, str, str]]]) -> str:
    """``text`` with the CAx-IF attribute entities of each named product added to its DATA section.

    Parameters
    ----------
    text : str
        A Part 21 file as OpenCascade wrote it.
    rows_by_product : mapping of product name -> rows of :func:`attribute_rows`
        Products without rows are left alone. When the file has one product only, any single
        key stands for it.

    Raises
    ------
    ExportError
        A named product is not in the file, or has no shape representation.
    """
    if not any(rows_by_product.values()):
        return text
    return _apply(text, _attribute_edits(text, Part21Index(text), rows_by_product))


_STYLE_ROOT = "MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION("


def _renumbered(body: str, new: dict[int, int]) -> str:
    """``body`` with the references in ``new`` replaced (strings left alone)."""
    parts, last = [], 0
    for q in _QUOTED.finditer(body):
        parts += [
            _REF.sub(lambda m: f"#{new.get(int(m.group(1)), int(m.group(1)))}", body[last : q.start()]),
            q.group(0),
        ]
        last = q.end()
    parts.append(_REF.sub(lambda m: f"#{new.get(int(m.group(1)), int(m.group(1)))}", body[last:]))
    return "".join(parts)


def _style_edits(text: str, index: Part21Index) -> list[Edit]:
    """The presentation (colour) entities OpenCascade writes last, in an order that depends on the
    file's content only: grouped by presentation representation, sorted by the context and the
    items they style, each group depth first, renumbered over the same ids. Left as it is when the
    tail is not self-contained (nothing after it, nothing outside it referred to from inside)."""
    first = text.find(_STYLE_ROOT, index.start, index.end)
    if first < 0:
        return []
    begin = text.rfind("\n#", index.start, first) + 1
    tail = text[begin : index.end]
    ents = {int(i): b for i, b in _ENTITY.findall(tail)}
    if not ents or len(_ENTITY.sub("", tail).strip()) > 0:
        return []
    t0 = min(ents)
    refs = {i: _refs(b) for i, b in ents.items()}
    outside = any(r >= t0 and r not in ents for v in refs.values() for r in v)
    if outside or set(range(t0, t0 + len(ents))) != set(ents):
        return []

    def key(i: int) -> tuple:
        styled = [refs[r] for r in refs[i] if r in ents]
        return refs[i][-1], sorted(tuple(x for x in s if x < t0) for s in styled)

    order: list[int] = []
    seen: set[int] = set()

    def visit(i: int) -> None:  # depth first, iteratively (groups are shallow, but be safe)
        stack = [i]
        while stack:
            j = stack.pop()
            if j in seen or j not in ents:
                continue
            seen.add(j)
            order.append(j)
            stack.extend(reversed(refs[j]))

    for i in sorted((i for i, b in ents.items() if b.startswith(_STYLE_ROOT)), key=key):
        visit(i)
    for i in sorted(ents):
        visit(i)
    new = {old: t0 + k for k, old in enumerate(order)}
    block = "".join(f"#{new[i]} = {_renumbered(ents[i], new)};\n" for i in order)
    return [(begin, index.end, block)]


def _occurrence_edits(text: str, index: Part21Index) -> list[Edit]:
    """NEXT_ASSEMBLY_USAGE_OCCURRENCE ids numbered 1, 2, ... in file order (OpenCascade takes them
    from a counter that runs on over the process's files)."""
    edits, k = [], 0
    head_of = re.compile(r"#\d+\s*=\s*NEXT_ASSEMBLY_USAGE_OCCURRENCE\s*\(\s*'(?:[^']|'')*'")
    for i, _ in index.of_type("NEXT_ASSEMBLY_USAGE_OCCURRENCE"):
        m = head_of.match(text, index._offset(i))
        if m is None:
            continue
        k += 1
        quote = text.index("'", m.start())
        edits.append((quote, m.end(), f"'{k}'"))
    return edits


def canonical_order(text: str) -> str:
    """``text`` made independent of OpenCascade's hash-map order and process-wide counters.

    OpenCascade 7.9 writes the colours of assembly components from a map keyed by shape addresses,
    and numbers assembly occurrences from a counter kept across files, so one document written
    twice (or in a forked child) gave different files. Here the colour entities at the end of the
    DATA section are put in an order of their content and the occurrences numbered from 1: the
    same document gives the same DATA section.
    """
    index = Part21Index(text)
    return _apply(text, _style_edits(text, index) + _occurrence_edits(text, index))


def finish(text: str, rows_by_product: Mapping[str, list[tuple[str, str, str]]]) -> str:
    """:func:`canonical_order` and :func:`append_attributes` in one pass over the text (one
    index, one join: the assembly of a 1e6-point run is a 22 MB file)."""
    index = Part21Index(text)
    edits = _style_edits(text, index) + _occurrence_edits(text, index)
    return _apply(text, edits + _attribute_edits(text, index, rows_by_product))
