"""The documentation runs as written.

Every fenced ``python`` block of README.md and docs/**/*.md is executed, the blocks of
one file in order in one namespace, with the installed plugins' entry points loaded as
in a user's session (docs/contributing.md, "Code in the docs"). A block preceded by
``<!-- requires: mod1, mod2 -->`` is skipped when one of those modules cannot be
imported. Illustrative Python uses the ``py`` fence.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import vpi_marl
from vpi_marl import plugins, registry

ROOT = Path(__file__).parent.parent
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(
    r"^(?:<!-- requires: (?P<requires>[\w., ]+) -->\n)?```python\n(?P<code>.*?)^```$",
    flags=re.DOTALL | re.MULTILINE,
)
README = (ROOT / "README.md").read_text()


def python_blocks(text: str) -> list[tuple[list[str], str]]:
    """``(required modules, code)`` of every ``python`` block of ``text``, in order."""
    return [
        ([m.strip() for m in (match["requires"] or "").split(",") if m.strip()], match["code"])
        for match in BLOCK.finditer(text)
    ]


def test_block_convention() -> None:
    text = (
        "<!-- requires: torch, no_such_module_xyz -->\n```python\nimport torch\n```\n"
        "```py\nnot run\n```\n```python\nx = 1\n```\n"
    )
    assert python_blocks(text) == [
        (["torch", "no_such_module_xyz"], "import torch\n"),
        ([], "x = 1\n"),
    ]


def _missing(modules: list[str]) -> list[str]:
    return [m for m in modules if importlib.util.find_spec(m) is None]


WITH_BLOCKS = [path for path in DOC_FILES if python_blocks(path.read_text())]


def test_the_docs_have_python_blocks() -> None:
    names = {str(path.relative_to(ROOT)) for path in WITH_BLOCKS}
    assert {"README.md", "docs/getting-started.md", "docs/plugins.md"} <= names


@pytest.mark.parametrize("path", WITH_BLOCKS, ids=lambda p: str(p.relative_to(ROOT)))
def test_python_blocks_run(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocks = python_blocks(path.read_text())
    monkeypatch.chdir(tmp_path)  # files a block writes land in a temporary directory
    # As a user runs them: the installed plugins are names like the built-in ones.
    monkeypatch.setenv(plugins.DISABLE_AUTOLOAD_ENV, "0")
    plugins.reset_plugins()
    namespace: dict = {"__name__": "__doc_example__"}
    ran = 0
    try:
        for number, (requires, code) in enumerate(blocks, start=1):
            if _missing(requires):
                continue
            try:
                # dont_inherit: the block compiles as a user's script does, without this
                # module's __future__ imports (string annotations break dataclasses here).
                block = compile(
                    code, f"{path.name}, python block {number}", "exec", dont_inherit=True
                )
                exec(block, namespace)
            except Exception as error:
                raise AssertionError(
                    f"{path.name}, python block {number} failed: {error!r}"
                ) from error
            ran += 1
    finally:
        plugins.reset_plugins()
    if not ran:
        missing = sorted({m for requires, _ in blocks for m in _missing(requires)})
        pytest.skip(f"every python block needs a missing module: {', '.join(missing)}")


def test_readme_examples_do_what_they_say() -> None:
    blocks = [code for _, code in python_blocks(README)]
    simulation = next(code for code in blocks if "run_episode" in code)
    namespace: dict = {}
    exec(simulation, namespace)
    assert namespace["result"].metrics["collided"] is False


def test_readme_plugin_example_registers_a_working_predictor() -> None:
    blocks = [code for _, code in python_blocks(README)]
    plugin_code = next(code for code in blocks if "register_predictors" in code)
    namespace: dict = {}
    exec(plugin_code, namespace)
    plugin = types.SimpleNamespace(register_predictors=namespace["register_predictors"])
    name = plugins.register_plugin(plugin, name="readme-example")
    try:
        predictor = registry.resolve("predictor", "last_velocity").factory(None)
        history = np.array([[0.0, -1.0, 0.5, 1.5]])
        out = predictor.predict(history, 3, 0.1)
        assert out.shape == (3, 4)
        assert np.allclose(out[2], [0.15, -0.55, 0.5, 1.5])
        metrics = vpi_marl.run_episode(predictor="last_velocity", seed=0).metrics
        assert metrics["predictor_layer"] == "last_velocity"
    finally:
        plugins.unregister_plugin(name)
    assert "last_velocity" not in registry.names("predictor")


def test_the_guides_accelerate_predicts_as_the_example_plugin(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # docs/plugins.md section 14's shared equation, against the example's predict.
    guide = (ROOT / "docs" / "plugins.md").read_text()
    (code,) = re.findall(
        r"^```py\n(import numpy as np\n\n\ndef accelerate.*?)^```$", guide, re.S | re.M
    )
    namespace: dict[str, object] = {}
    exec(code, namespace)
    path = ROOT / "plugins" / "vpi-marl-example-predictor" / "vpi_marl_example_predictor.py"
    spec = importlib.util.spec_from_file_location("guide_example_predictor", path)
    assert spec is not None and spec.loader is not None
    example = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, example)  # for its dataclass
    spec.loader.exec_module(example)
    settings = example.ConstantAccelerationSettings(max_accel=0.5)
    predictor = example.ConstantAccelerationPredictor(vpi_marl.make_params("paper"), settings)
    # A diagonal acceleration of 2 m/s^2 per component: clipped by its magnitude.
    history = np.array([[0.0, 0.0, 1.0, 1.0], [0.1, 0.1, 1.2, 1.2]])
    times = np.arange(1, 16) * 0.1
    accelerate = namespace["accelerate"]
    assert callable(accelerate)
    expected = predictor.predict(history, 15, 0.1)
    np.testing.assert_allclose(accelerate(history[-1], history[-2], times, 0.1, 0.5), expected)


def test_the_hook_lists_name_every_hook() -> None:
    from vpi_marl import hookspecs
    from vpi_marl.hookspecs import HOOK_OF_KIND

    readme = (ROOT / "plugins" / "vpi-marl-example-predictor" / "README.md").read_text()
    listed = readme.split("The other layer kinds work the same way")[1].split(".protocols")[0]
    others = [hook for hook in HOOK_OF_KIND.values() if hook != "register_predictors"]
    assert [hook for hook in others if f"`{hook}`" not in listed] == []
    assert hookspecs.__doc__ is not None
    assert [hook for hook in HOOK_OF_KIND.values() if hook not in hookspecs.__doc__] == []


# -- generated pages ---------------------------------------------------------------------------
def _hooks() -> types.ModuleType:
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "docs" / "hooks.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("docs_hooks", module)
    spec.loader.exec_module(module)
    return module


def test_pages_have_their_generated_sections() -> None:
    assert "<!-- generated: parameters -->" in (ROOT / "docs" / "parameters.md").read_text()
    assert "<!-- generated: env-card -->" in (ROOT / "docs" / "environment.md").read_text()


def test_parameters_table_has_every_parameter_of_both_presets() -> None:
    table = _hooks().parameters_table()
    rows = [line for line in table.splitlines()[2:]]
    assert [row.split("|")[1].strip().strip("`") for row in rows] == list(
        vpi_marl.params.PARAM_NAMES
    )
    gap_mean = next(row for row in rows if row.startswith("| `gap_mean`"))
    assert "| s | **`2.5`** | **`4.0`** |" in gap_mean
    assert "| `dt` | s | `0.1` | `0.1` | a finite number, > 0 |" in table


def test_env_card_is_the_module_docstring_as_markdown() -> None:
    card = _hooks().env_card()
    assert "====" not in card and "``" not in card and ":class:" not in card
    assert "| pedestrian | (2,) | desired velocity [vx, vy] in +-v_p,max;" in card
    observation_rows = [line for line in card.splitlines() if re.match(r"\| \d", line)]
    assert len(observation_rows) >= 8 + 9  # both observation tables, merged rows included
    assert "(T_pred = prediction_steps dt if none)" in card  # a continuation line
    assert "Version history" in card


def test_unknown_marker_is_an_error() -> None:
    with pytest.raises(ValueError, match="generated: 'nothing'"):
        _hooks().expand("<!-- generated: nothing -->\n")


def test_paper_vs_reference_table_lists_exactly_the_parameters_that_differ() -> None:
    from vpi_marl.params import PARAM_NAMES, PRESETS

    page = (ROOT / "docs" / "paper-vs-reference.md").read_text()
    section = page[page.index("## The presets") :].split("\n## ")[0]
    listed = set(re.findall(r"`(\w+)`", " ".join(re.findall(r"^\| ([^|]+) \|", section, re.M))))
    differ = {
        n for n in PARAM_NAMES if getattr(PRESETS["paper"], n) != getattr(PRESETS["reference"], n)
    }
    assert listed == differ


# -- snippets and links ------------------------------------------------------------------------
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
#: Anything that looks like a pymdownx.snippets marker, however mangled (``--8 < --``).
SNIPPET_LIKE = re.compile(r"-+[ \t]*8[ \t]*<[ \t]*-+")
#: A well-formed snippet line: ``--8<-- "path"`` or ``--8<-- "path:start:end"`` (lines).
SNIPPET = re.compile(r'^[ \t]*--8<-- "(?P<path>[^":]+)(?::(?P<start>\d+):(?P<end>\d+))?"$')
FENCE = re.compile(r"^[ \t]*```.*?^[ \t]*```[ \t]*$", flags=re.DOTALL | re.MULTILINE)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(
    r"\]\((?P<inline>[^)\s]+)(?:[ \t]+\"[^\"]*\")?\)"
    r"|^[ \t]*\[[^\]]+\]:[ \t]*(?P<reference>\S+)"
    r"|(?:href|src)=\"(?P<html>[^\"]+)\"",
    flags=re.MULTILINE,
)
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def snippet_errors(text: str) -> list[str]:
    """What is wrong with the snippet markers of ``text`` (a page of docs/)."""
    errors = []
    for number, line in enumerate(text.splitlines(), start=1):
        marks = SNIPPET_LIKE.findall(line)
        if any(mark != "--8<--" for mark in marks):
            errors.append(f"line {number}: malformed snippet marker: {line.strip()!r}")
        elif line.lstrip().startswith("--8<--") and not SNIPPET.match(line):
            errors.append(f'line {number}: expected --8<-- "path", got {line.strip()!r}')
    return errors


def _heading_level(line: str) -> int:
    match = re.match(r"^(#{1,6}) ", line)
    return len(match[1]) if match else 0


def _included(line: str) -> list[str] | None:
    """The lines a snippet line includes, or None if it is not one."""
    match = SNIPPET.match(line)
    if match is None:
        return None
    lines = (ROOT / match["path"]).read_text().splitlines()
    if match["start"] is None:
        return lines
    return lines[int(match["start"]) - 1 : int(match["end"])]


def expand_snippets(text: str) -> str:
    """``text`` with every snippet line replaced by what it includes."""
    out = []
    for line in text.splitlines():
        included = _included(line)
        out.extend([line] if included is None else included)
    return "\n".join(out)


def escaping_links(page: Path, docs: Path = DOCS) -> list[str]:
    """Relative link targets of ``page`` (snippets included) that leave ``docs``."""
    text = INLINE_CODE.sub("", FENCE.sub("", expand_snippets(page.read_text())))
    bad = []
    for match in LINK.finditer(text):
        target = match["inline"] or match["reference"] or match["html"]
        if SCHEME.match(target) or target.startswith("#"):
            continue
        path = target.split("#")[0]
        resolved = (page.parent / path).resolve()
        if target.startswith("/") or not resolved.is_relative_to(docs.resolve()):
            bad.append(target)
    return bad


def test_snippet_checks_can_fail(tmp_path: Path) -> None:
    assert snippet_errors('--8<-- "README.md"\nfiles with `--8<-- "path"`\n') == []
    for bad in ('--8 < --"README.md"', '-- 8<-- "README.md"', '--8<--"README.md"', "--8<--"):
        assert snippet_errors(bad), bad
    page = tmp_path / "docs" / "page.md"
    page.parent.mkdir()
    page.write_text(
        "[a](other.md) [b](https://example.org) [c](#anchor) `[d](../code.md)`\n"
        "[e](../README.md) ![f](/abs.png)\n[g]: ../../x.md\n```md\n[h](../in-a-fence.md)\n```\n"
    )
    assert escaping_links(page, page.parent) == ["../README.md", "/abs.png", "../../x.md"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_snippet_markers_are_well_formed_and_their_files_exist(page: Path) -> None:
    text = page.read_text()
    assert snippet_errors(text) == []
    for number, line in enumerate(text.splitlines(), start=1):
        match = SNIPPET.match(line)
        if match is None:
            continue
        source = ROOT / match["path"]
        assert source.is_file(), f"line {number}: {match['path']} does not exist"
        if match["start"] is None:
            continue
        # A line range must include whole sections, so that an edit of the included file
        # that shifts its lines fails here instead of including the wrong text.
        lines = source.read_text().splitlines()
        start, end = int(match["start"]), int(match["end"])
        assert 1 <= start <= end <= len(lines), f"line {number}: {start}:{end} out of range"
        level = _heading_level(lines[start - 1])
        assert level, f"line {number}: {match['path']}:{start} is not a heading"
        after = next((line for line in lines[end:] if line.strip()), None)
        assert after is None or 0 < _heading_level(after) <= level, (
            f"line {number}: {match['path']}:{end} does not end a section (next: {after!r})"
        )


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_stay_inside_docs(page: Path) -> None:
    assert escaping_links(page) == [], "links outside docs/ are broken in the built site"


def test_the_home_page_lists_every_page() -> None:
    index = (DOCS / "index.md").read_text()
    linked = set(re.findall(r"\]\(([\w-]+\.md)\)", index))
    pages = {page.name for page in DOCS.glob("*.md")} - {"index.md"}
    assert pages - linked == set()


#: The fence languages of docs/contributing.md's convention.
FENCE_LANGUAGES = {"python", "py", "bash", "console", "text", "toml"}


@pytest.mark.parametrize("path", DOC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_fences_follow_the_convention(path: Path) -> None:
    openings = re.findall(r"^[ \t]*```(\S*)", FENCE.sub("", path.read_text()), re.M)
    assert openings == [], f"unclosed fence: {openings}"
    languages = set(
        re.findall(r"^[ \t]*```(\S*).*?^[ \t]*```[ \t]*$", path.read_text(), re.M | re.S)
    )
    assert languages <= FENCE_LANGUAGES, languages - FENCE_LANGUAGES


def test_the_readme_layout_names_every_module_of_the_package() -> None:
    readme = (ROOT / "README.md").read_text()
    layout = readme[readme.index("## Layout") :]
    package = ROOT / "vpi_marl"
    names = [p.name for p in package.glob("*.py") if p.name != "__init__.py"]
    names += [f"{p.name}/" for p in package.iterdir() if (p / "__init__.py").exists()]
    assert [name for name in sorted(names) if f"`{name}`" not in layout] == []
