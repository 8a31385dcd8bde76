"""MkDocs hooks: pages generated from the code at build time, so they cannot drift.

A page includes generated content with a marker comment on a line of its own:

* ``<!-- generated: parameters -->``: every parameter of :class:`vpi_marl.params.Params`
  with its unit, its default in each preset, its allowed range and its description.
* ``<!-- generated: env-card -->``: the module docstring of :mod:`vpi_marl.crossing_v0`
  (the environment's card), its reStructuredText tables turned into Markdown.
* ``<!-- generated: kinds -->``: the table of layer kinds (:data:`vpi_marl.kinds.KINDS`)
  with each kind's hook, protocol, default, check and built-in layers.
* ``<!-- generated: layer-settings -->``: the settings of every built-in layer that has
  some, with their defaults, units, allowed values and descriptions.
* ``<!-- generated: crowd-env-card -->``, ``crowd-settings``, ``crowd-pedestrian-settings``:
  :mod:`vpi_marl.crowd_crossing_v0`'s card, the ``crowd_crossing`` scenario's settings and
  the crowd pedestrian's.

The docstrings use a little reStructuredText (cross-reference roles such as
``:class:`~vpi_marl.params.Params```, simple tables, underlined headings, ``::`` before
a literal block). :class:`RestructuredText`, a Griffe extension that mkdocstrings loads
from this file, turns it into Markdown for the API reference: roles become optional
cross-references (a link where the target is documented, code otherwise).
"""

from __future__ import annotations

import dataclasses
import html
import re
import types
from typing import Any

import griffe

from vpi_marl import crossing_v0, crowd_crossing_v0, plugins, registry
from vpi_marl.crowd.pedestrians import CrowdPedestrianSettings
from vpi_marl.crowd.scenario import CrowdSettings
from vpi_marl.kinds import KINDS
from vpi_marl.params import PRESETS, Params
from vpi_marl.settings import REQUIRED, Settings, allowed

MARKER = re.compile(r"^<!-- generated: ([a-z-]+) -->$", flags=re.MULTILINE)
_BORDER = re.compile(r"^=+( +=+)+ *$")
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj):`(~?)([^`]+)`")
_UNDERLINE = re.compile(r"^(-{3,}|~{3,}|\^{3,})$")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _value(value: Any) -> str:
    if isinstance(value, tuple):
        return "`" + ", ".join(f"{v:g}" for v in value) + "`"
    return f"`{value!r}`" if isinstance(value, str) else f"`{value}`"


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
            f"{_cell(allowed(Params, field))} | {_cell(field.metadata['doc'])} |"
        )
    return "\n".join(lines)


def _inline(text: str, module: str | None = None) -> str:
    """ReST roles to optional cross-references, double back-quotes to code spans.

    A role's target without a ``vpi_marl`` prefix is taken relative to ``module``.
    """

    def role(match: re.Match[str]) -> str:
        short, target = match.group(1) == "~", match.group(2).lstrip(".")
        title = target.rsplit(".", 1)[-1] if short else target
        if module is not None and not target.startswith("vpi_marl"):
            target = f"{module}.{target}"
        return (
            f'<autoref identifier="{html.escape(target)}" optional>'
            f"<code>{html.escape(title)}</code></autoref>"
        )

    return _ROLE.sub(role, text).replace("``", "`")


def _table(block: list[str], module: str | None = None) -> list[str]:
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
    out += ["| " + " | ".join(_cell(_inline(c, module)) for c in row) + " |" for row in body]
    return out


def rst_to_markdown(text: str, module: str | None = None) -> str:
    """Docstring reST as Markdown: simple tables, underlined headings, ``::``, roles."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        following = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and _UNDERLINE.match(following) and len(following) >= len(line.strip()):
            out.append(f"**{_inline(line.strip(), module)}**")  # a heading inside a docstring
            i += 2
            continue
        if not _BORDER.match(line):
            if line.endswith("::"):
                line = line[:-1]  # "text::" introduces a literal block: "text:"
            out.append(_inline(line, module))
            i += 1
            continue
        end = i + 1
        borders = 1
        last_border = 3 if end + 1 < len(lines) and _BORDER.match(lines[end + 1]) else 2
        while end < len(lines) and borders < last_border:
            if _BORDER.match(lines[end]):
                borders += 1
            end += 1
        if out and out[-1]:
            out.append("")
        out += _table(lines[i:end], module)
        out.append("")
        i = end
    return "\n".join(out)


class RestructuredText(griffe.Extension):
    """Griffe extension: every docstring's reStructuredText as Markdown."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Convert the docstring of ``obj`` as soon as it is loaded."""
        if obj.docstring is not None:
            module = obj.module.path if obj.kind is not griffe.Kind.MODULE else obj.path
            obj.docstring.value = rst_to_markdown(obj.docstring.value, module)


def env_card(module: types.ModuleType = crossing_v0) -> str:
    """The module docstring of an env (:mod:`vpi_marl.crossing_v0`) as Markdown, title dropped."""
    doc = module.__doc__ or ""
    summary, _, body = doc.strip().partition("\n")
    return f"*{summary.strip()}*\n\n{rst_to_markdown(body.strip(), module.__name__)}"


def _builtin_layers() -> dict[str, list[registry.LayerEntry]]:
    return {
        kind: sorted(
            (e for e in entries.values() if e.distribution == plugins.BUILTIN_DISTRIBUTION),
            key=lambda e: e.name,
        )
        for kind, entries in registry.layers().items()
    }


def kinds_table() -> str:
    """The Markdown table of the layer kinds, one row per entry of ``KINDS``."""
    builtin = _builtin_layers()
    lines = [
        "| kind (keyword) | role | stage | hook | protocol | default | check | built-in layers |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind in KINDS:
        names = ", ".join(f"`{e.name}`" for e in builtin[kind.name])
        lines.append(
            f"| `{kind.name}` | {kind.role} | {kind.stage} | `{kind.hook}` | "
            f"`{kind.protocol.__name__}` | `{kind.default}` | `{kind.check}` | {names} |"
        )
    return "\n".join(lines)


def settings_table(settings: type[Settings]) -> list[str]:
    """The Markdown table of a settings class: default, unit, allowed values, meaning."""
    out = ["| setting | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for name, default, unit, allowed_text, doc in settings.describe():
        shown = "required" if default is REQUIRED else f"`{default!r}`"
        out.append(f"| `{name}` | {shown} | {_cell(unit)} | {_cell(allowed_text)} | {_cell(doc)} |")
    return out


def layer_settings() -> str:
    """A Markdown table per built-in layer with settings."""
    out = []
    for kind, entries in _builtin_layers().items():
        for entry in entries:
            if entry.settings is None:
                continue
            out += [f"**`{kind}` `{entry.name}`** (`{entry.settings.__name__}`)", ""]
            out += settings_table(entry.settings)
            out.append("")
    return "\n".join(out).rstrip()


GENERATORS = {
    "parameters": parameters_table,
    "env-card": env_card,
    "kinds": kinds_table,
    "layer-settings": layer_settings,
    "crowd-env-card": lambda: env_card(crowd_crossing_v0),
    "crowd-settings": lambda: "\n".join(settings_table(CrowdSettings)),
    "crowd-pedestrian-settings": lambda: "\n".join(settings_table(CrowdPedestrianSettings)),
}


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
