"""MkDocs hooks: pages generated from the code at build time, so they cannot drift.

A page includes generated content with a marker comment on a line of its own:

* ``<!-- generated: parameters -->``: every parameter of :class:`vpi_marl.params.Params`
  with its unit, its default in each preset, its allowed range and its description.
* ``<!-- generated: env-card -->``: the module docstring of :mod:`vpi_marl.crossing_v0`
  (the environment's card), its reStructuredText tables turned into Markdown.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

from vpi_marl import crossing_v0
from vpi_marl.params import PRESETS, Params

MARKER = re.compile(r"^<!-- generated: ([a-z-]+) -->$", flags=re.MULTILINE)
_BORDER = re.compile(r"^=+( +=+)+ *$")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _value(value: Any) -> str:
    if isinstance(value, tuple):
        return "`" + ", ".join(f"{v:g}" for v in value) + "`"
    return f"`{value!r}`" if isinstance(value, str) else f"`{value}`"


def allowed_range(field: dataclasses.Field[Any]) -> str:
    """The allowed values of a parameter, from its metadata, in words."""
    meta = field.metadata
    if meta["choices"] is not None:
        return "one of " + ", ".join(f"`{c!r}`" for c in meta["choices"])
    if field.type == "bool":
        return "`True`, `False`"
    if str(field.type).startswith("tuple"):
        return "non-empty, each >= 0"
    ops = (("gt", ">"), ("ge", ">="), ("le", "<="))
    bounds = [f"{op} {meta[key]:g}" for key, op in ops if meta[key] is not None]
    kind = "integer" if field.type == "int" else "finite"
    return ", ".join([kind, *bounds])


def parameters_table() -> str:
    """The Markdown table of every parameter; rows whose presets differ are marked."""
    names = list(PRESETS)
    lines = [
        "| parameter | unit | " + " | ".join(f"`{n}`" for n in names) + " | allowed | meaning |",
        "|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for field in dataclasses.fields(Params):
        values = [getattr(PRESETS[n], field.name) for n in names]
        differs = any(v != values[0] for v in values)
        cells = [_value(v) for v in values]
        if differs:
            cells = [f"**{c}**" for c in cells]
        name = f"`{field.name}`"
        lines.append(
            f"| {name} | {_cell(field.metadata['unit'])} | {' | '.join(cells)} | "
            f"{_cell(allowed_range(field))} | {_cell(field.metadata['doc'])} |"
        )
    return "\n".join(lines)


def _inline(text: str) -> str:
    """ReST inline markup to Markdown: roles and double back-quotes to code spans."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


def _table(block: list[str]) -> list[str]:
    """A reStructuredText simple table (its lines, borders included) as Markdown."""
    spans = [m.span() for m in re.finditer(r"=+", block[0])]
    borders = [i for i, line in enumerate(block) if _BORDER.match(line)]
    has_header = len(borders) == 3
    rows: list[list[str]] = []
    for i, line in enumerate(block):
        if i in borders:
            if has_header and i == borders[1]:
                rows.append([])  # the header ends here
            continue
        # Cut at the column starts: text may run past a column's border into the gap.
        starts = [start for start, _ in spans]
        ends = [*starts[1:], len(line)]
        cells = [line[s:e].strip() for s, e in zip(starts, ends, strict=True)]
        if cells[0] or not rows or rows[-1] == []:
            rows.append(cells)
        else:  # a continuation line: its text belongs to the row above
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], cells, strict=True)]
    if has_header:
        split = rows.index([])
        header, body = rows[:split], rows[split + 1 :]
        head = [" ".join(parts).strip() for parts in zip(*header, strict=True)]
    else:
        head, body = [" "] * len(spans), rows
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(spans)]
    out += ["| " + " | ".join(_cell(_inline(c)) for c in row) + " |" for row in body]
    return out


def rst_to_markdown(text: str) -> str:
    """The env card's docstring as Markdown: simple tables and inline markup converted."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        if not _BORDER.match(lines[i]):
            out.append(_inline(lines[i]))
            i += 1
            continue
        end = i + 1
        borders = 1
        last_border = 3 if end + 2 < len(lines) and _BORDER.match(lines[end + 1]) else 2
        while end < len(lines) and borders < last_border:
            if _BORDER.match(lines[end]):
                borders += 1
            end += 1
        if out and out[-1]:
            out.append("")
        out += _table(lines[i:end])
        out.append("")
        i = end
    return "\n".join(out)


def env_card() -> str:
    """The module docstring of :mod:`vpi_marl.crossing_v0` as Markdown, title dropped."""
    doc = crossing_v0.__doc__ or ""
    summary, _, body = doc.strip().partition("\n")
    return f"*{summary.strip()}*\n\n{rst_to_markdown(body.strip())}"


GENERATORS = {"parameters": parameters_table, "env-card": env_card}


def expand(markdown: str) -> str:
    """``markdown`` with every marker replaced by its generated content.

    Raises:
        ValueError: for a marker that names no generator.
    """

    def replace(match: re.Match[str]) -> str:
        name = match.group(1)
        if name not in GENERATORS:
            raise ValueError(f"generated: {name!r}: expected one of {sorted(GENERATORS)}")
        return GENERATORS[name]()

    return MARKER.sub(replace, markdown)


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """MkDocs hook: expand the markers of every page."""
    return expand(markdown)
