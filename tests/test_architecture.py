"""The module map holds: data flows one way, a rule's code version comes from the module its script
calls, and no science module reaches up into the orchestration or into another module's private names."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from stepedge.io import import_closure

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "src" / "stepedge"

#: Layers bottom up, one folder each (the values are the modules directly in the package and the
#: ``config`` package); a module may import only modules of its own layer or below.
LAYERS = ["values", "render", "capture", "fit", "studies", "formats", "plots", "pipeline"]
#: Modules allowed to import Mitsuba or Dr.Jit.
RENDERERS = {"render.scene", "render.volpath", "render.fastpath", "render.microfacet"}
#: At most this many modules sit directly in the package (its ``__init__`` aside).
MAX_TOP_LEVEL_MODULES = 8


def _modules() -> list[str]:
    """Every module below the package (its root ``__init__``, the version, excluded)."""
    names = (".".join(p.relative_to(PKG).with_suffix("").parts).removesuffix(".__init__") for p in PKG.rglob("*.py"))
    return sorted(n for n in names if n != "__init__")


def _layer(module: str) -> int:
    top = module.split(".")[0]
    folder = top if (PKG / top).is_dir() and top != "config" else "values"
    assert folder in LAYERS, f"stepedge.{module}: folder {folder!r} is no layer of {LAYERS}"
    return LAYERS.index(folder)


def test_every_folder_is_a_layer_and_few_modules_sit_at_the_top():
    folders = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert folders - {"config"} == set(LAYERS) - {"values"}
    top = sorted(p.stem for p in PKG.glob("*.py") if p.name != "__init__.py")
    assert len(top) <= MAX_TOP_LEVEL_MODULES, top


@pytest.mark.parametrize("module", _modules())
def test_imports_run_downwards_only(module):
    own = _layer(module)
    for name in import_closure(module):
        assert _layer(name) <= own, f"stepedge.{module} (layer {own}) imports stepedge.{name} (layer {_layer(name)})"


@pytest.mark.parametrize("module", _modules())
def test_no_private_names_of_other_modules(module):
    path = PKG / (module.replace(".", "/") + ".py")
    if not path.is_file():
        path = PKG / module.replace(".", "/") / "__init__.py"
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("stepedge"):
            private = [a.name for a in node.names if a.name.startswith("_") and a.name != "__version__"]
            assert not private, f"stepedge.{module} imports private {private} from {node.module}"


@pytest.mark.parametrize("module", _modules())
def test_only_the_renderers_import_mitsuba(module):
    if module in RENDERERS:
        return
    path = PKG / (module.replace(".", "/") + ".py")
    if not path.is_file():
        path = PKG / module.replace(".", "/") / "__init__.py"
    text = path.read_text()
    assert not re.search(r"^\s*(import|from)\s+(mitsuba|drjit)\b", text, re.M), module


def _rules() -> dict[str, tuple[str, str]]:
    """rule name -> (script path, module named in its code_version)."""
    out = {}
    for smk in (REPO / "workflow" / "rules").glob("*.smk"):
        for block in re.split(r"^rule ", smk.read_text(), flags=re.M)[1:]:
            name = block.split(":", 1)[0].strip()
            script = re.search(r'script:\s*"([^"]+)"', block)
            version = re.search(r'code_version\("([^"]+)"\)', block)
            if script:
                assert version, f"rule {name} runs a script but has no code_version"
                out[name] = (script.group(1), version.group(1))
    return out


def test_every_rule_versions_the_module_its_script_calls():
    rules = _rules()
    assert len(rules) >= 11
    for name, (script, module) in rules.items():
        text = (REPO / "workflow" / "rules" / script).resolve().read_text()
        called = set(re.findall(r"^from (stepedge\.pipeline\.\w+) import", text, re.M)) - {
            "stepedge.pipeline.workflow",
            "stepedge.pipeline.stage",
        }
        assert called == {module}, f"rule {name}: script imports {called}, code_version names {module}"


def test_a_fit_change_does_not_re_render_the_dictionary():
    render = set(import_closure("stepedge.pipeline.render_shard"))
    for science in (
        "fit.search",
        "fit.measurement",
        "fit.flatness",
        "fit.distance",
        "plots.fit",
        "formats.tables",
        "capture.calibration",
    ):
        assert science not in render, science
    study = set(import_closure("stepedge.pipeline.robustness_render"))
    assert "studies.robustness_analysis" not in study and "plots.robustness" not in study


def test_the_module_map_is_the_one_the_source_makes():
    """``docs/architecture.md`` holds the module map that :mod:`stepedge.pipeline.module_map` makes from the source
    now (every module, its layer folder, its docstring's first sentence); the other module lists point to it."""
    from stepedge.pipeline import module_map

    page = REPO / "docs" / "architecture.md"
    table = module_map.table_in(page.read_text())
    assert table is not None, f"{page}: no module map between {module_map.BEGIN!r} and {module_map.END!r}"
    assert table == module_map.module_table(PKG), (
        f"{page.relative_to(REPO)}: the module map is out of date (a module added, moved or its docstring's first "
        f"sentence changed); run: {module_map.WRITE_COMMAND}"
    )
    names = {name for _, name, _ in module_map.module_rows(PKG)}
    assert names == {"stepedge"} | {f"stepedge.{m}" for m in _modules()}
    for doc in ("README.md", "DEVELOPERS.md", "src/stepedge/formats/__init__.py"):
        assert "docs/architecture.md" in (REPO / doc).read_text(), f"{doc} does not point to the module map"


def test_the_module_map_generator_takes_first_sentences():
    from stepedge.pipeline.module_map import BEGIN, END, first_sentence, replace_table, table_in

    assert first_sentence("The fit of Eq. 2, by Elek et al. 2021. More.") == "The fit of Eq. 2, by Elek et al. 2021."
    assert first_sentence("One line\nover two: no stop\n\nSecond paragraph.") == "One line over two: no stop"
    assert first_sentence(None) == first_sentence("  ") == "(no docstring)"
    page = f"# A\n\n{BEGIN}\nold\n{END}\n\ntail\n"
    assert table_in(replace_table(page, "| new |\n")) == "| new |\n"
    assert replace_table(page, "| new |\n").endswith(f"{END}\n\ntail\n")
    with pytest.raises(ValueError):
        replace_table("# no markers\n", "| new |\n")


#: The house's sizes: no module over this many lines, and at most MAX_LONG_FUNCTIONS functions over
#: MAX_FUNCTION_LINES lines.
MAX_MODULE_LINES, MAX_FUNCTION_LINES, MAX_LONG_FUNCTIONS = 600, 80, 3


def test_modules_and_functions_keep_the_house_sizes():
    long_modules, long_functions = [], []
    for path in sorted(PKG.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(PKG)
        if len(text.splitlines()) > MAX_MODULE_LINES:
            long_modules.append(f"{rel} ({len(text.splitlines())} lines)")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long_functions.append(f"{rel}:{node.name} ({n} lines)")
    assert not long_modules, f"modules over {MAX_MODULE_LINES} lines: {long_modules}"
    assert len(long_functions) <= MAX_LONG_FUNCTIONS, f"functions over {MAX_FUNCTION_LINES} lines: {long_functions}"
