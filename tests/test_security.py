"""Security properties checked on the source: what `gradientd run` can be made to do.

- no shell-outs or process spawning anywhere in the code `gradientd run` imports (an AST
  walk of its import closure inside the package), and no os.system / shell=True at all;
- YAML only through the safe loader; no pickle/marshal/shelve;
- the one exec() (gradientd.can.extract's generated extractors) is fed numbers only: the
  generated source, for the bundled DBC and for a DBC with hostile names and comments,
  contains no name or string that came from the DBC;
- /metrics binds 127.0.0.1 unless configured otherwise.
The running daemon as an unprivileged user is tests/hil/test_faults_security.py.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

import pytest

import gradientd.can.codec as codec
import gradientd.can.extract as extract
from gradientd.config import default_config_path, load_config, parse_config
from gradientd.settings import MetricsSettings, parse_metrics
from gradientd.validate import parse_yaml

PACKAGE = Path(codec.__file__).resolve().parents[1]
REPO = PACKAGE.parent
SPAWN_MODULES = {"subprocess", "pty", "multiprocessing", "pexpect", "sh"}
SPAWN_CALLS = {
    "os.system",
    "os.popen",
    "os.fork",
    "os.forkpty",
    "os.posix_spawn",
    "os.posix_spawnp",
    *(f"os.exec{s}" for s in ("l", "le", "lp", "lpe", "v", "ve", "vp", "vpe")),
    *(f"os.spawn{s}" for s in ("l", "le", "lp", "lpe", "v", "ve", "vp", "vpe")),
    "asyncio.create_subprocess_exec",
    "asyncio.create_subprocess_shell",
}
UNSAFE_MODULES = {"pickle", "marshal", "shelve", "dill", "cloudpickle"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def _imports(tree: ast.AST, module: str) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")[: -node.level] if node.level else []
                base = ".".join([*parts, base] if base else parts)
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def _closure(roots: list[str]) -> set[str]:
    """Package modules reachable by imports (module level or in functions) from roots."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen or name not in MODULES:
            continue
        seen.add(name)
        tree = ast.parse(MODULES[name].read_text())
        for imp in _imports(tree, name):
            for candidate in (imp, imp.rpartition(".")[0]):
                if candidate in MODULES and candidate not in seen:
                    todo.append(candidate)
        # a "module:attr" string resolved at run time (gradientd.model.params.METHODS)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                mod = node.value.partition(":")[0]
                if ":" in node.value and mod in MODULES:
                    todo.append(mod)
    return seen


RUN_TIME = _closure(
    ["gradientd.commands.cli", "gradientd.commands.run", "gradientd.service.daemon"]
)


def _spawns(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom):
                names.append(node.module or "")
            found += [f"import {n}" for n in names if n.split(".")[0] in SPAWN_MODULES]
        elif isinstance(node, ast.Call):
            name = _dotted(node.func)
            if name in SPAWN_CALLS:
                found.append(f"{name}()")
            if any(k.arg == "shell" for k in node.keywords):
                found.append(f"{name}(shell=...)")
    return [f"{path.relative_to(REPO)}:{f}" for f in found]


def test_the_run_time_closure_is_what_we_think():
    assert {"gradientd.service.daemon", "gradientd.can.codec", "gradientd.estimation"} <= RUN_TIME
    assert {"gradientd.estimation.frontend", "gradientd.estimation.paper"} <= RUN_TIME
    # reached through params.METHODS strings
    assert "gradientd.estimation.robust" in RUN_TIME


def test_no_shell_outs_or_process_spawning_at_run_time():
    bad = [f for m in sorted(RUN_TIME) for f in _spawns(MODULES[m])]
    assert bad == [], f"`gradientd run` may spawn processes: {bad}"


def test_no_os_system_or_shell_anywhere_in_the_package():
    bad = [
        f
        for p in sorted(PACKAGE.rglob("*.py"))
        for f in _spawns(p)
        if "os.system" in f or "os.popen" in f or "shell=" in f
    ]
    assert bad == []


def test_yaml_only_through_the_safe_loader_and_no_unpickling():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                name = _dotted(node.func)
                if name in ("yaml.load", "yaml.load_all", "yaml.unsafe_load", "yaml.full_load"):
                    loader = {k.arg: _dotted(k.value) for k in node.keywords}.get("Loader", "")
                    if name in ("yaml.unsafe_load", "yaml.full_load") or "Safe" not in loader:
                        bad.append(f"{path.name}:{node.lineno}: {name}")
            loaders = ("FullLoader", "UnsafeLoader", "Loader")
            is_yaml = isinstance(node, ast.Attribute) and _dotted(node.value) == "yaml"
            if is_yaml and node.attr in loaders:
                bad.append(f"{path.name}:{node.lineno}: yaml.{node.attr}")
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
                if isinstance(node, ast.ImportFrom):
                    names.append(node.module or "")
                bad += [f"{path.name}: import {n}" for n in names if n in UNSAFE_MODULES]
    assert bad == []


def test_yaml_tags_never_construct_objects():
    for text in (
        "a: !!python/object/apply:os.system ['echo owned']",
        "a: !!python/name:os.system",
        "a: !!python/object:gradientd.config.Config {}",
        "a: !!python/tuple [1, 2]",
    ):
        with pytest.raises(ValueError, match="invalid YAML"):
            parse_yaml(text, "t.yaml")


def test_exec_and_eval_only_in_the_extractor():
    users = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and _dotted(node.func) in ("exec", "eval"):
                users.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert len(users) == 1 and users[0].startswith("can/extract.py:"), users


HOSTILE = "x'); __import__('os').system('touch /tmp/owned') #"


def _hostile_dbc(text: str) -> str:
    """The bundled DBC with code-looking text where a DBC may carry free text: a comment,
    a value-table entry (gear code 14) and a node name in a comment."""
    text = text.replace(
        'VAL_ 192 GearPosition 0 "NEUTRAL_PARK"',
        f'VAL_ 192 GearPosition 14 "{HOSTILE}" 0 "NEUTRAL_PARK"',
    )
    return text + f'CM_ SG_ 160 EngineSpeed "{HOSTILE}";\n'


ALLOWED_NAMES = {
    "def", "extract", "data", "t_s", "le", "be", "int", "from_bytes", "return", "None",
    "if", "not", "out", "append", "Sample", "g", "get", "round", "is",
    "in", "else", "sc", "v", "NAN",  # the signal forms (can.extract.compile_extractor)
}  # fmt: skip


def _generated_sources(monkeypatch, db, smap) -> list[str]:
    sources: list[str] = []
    real = compile

    def capture(source, filename, mode, *a, **kw):
        sources.append(source)
        return real(source, filename, mode, *a, **kw)

    monkeypatch.setattr(extract, "compile", capture, raising=False)
    codec.FrameDecoder(db, smap, integrity="lenient")
    return sources


def _assert_numbers_only(source: str) -> None:
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.NAME:
            ok = tok.string in ALLOWED_NAMES or tok.string.rstrip("0123456789") in (
                "r", "p", "sig", "gears", "mux", "ok", "bad", "pressed", "neg",
            )  # fmt: skip
            assert ok, f"unexpected name {tok.string!r} in generated code:\n{source}"
        elif tok.type == tokenize.STRING:
            assert tok.string in ("'little'", "'big'"), tok.string


def test_generated_extractors_carry_numbers_not_dbc_text(monkeypatch, tmp_path):
    config = load_config(REPO / "configs" / "jaguar-xkr.yaml")
    sources = _generated_sources(monkeypatch, config.can.db, config.signals)
    assert sources
    for source in sources:
        _assert_numbers_only(source)
    # a DBC whose comments and value tables try to smuggle code in
    dbc = tmp_path / "evil.dbc"
    dbc.write_text(_hostile_dbc((REPO / "dbc" / "gradientd.dbc").read_text()))
    text = (REPO / "configs" / "jaguar-xkr.yaml").read_text()
    text = text.replace("dbc: gradientd:gradientd.dbc", f"dbc: {dbc}")
    evil = parse_config(text, tmp_path / "evil.yaml")
    assert any(
        HOSTILE in str(v)
        for v in evil.can.db.get_message_by_name("TRANSMISSION_DATA")
        .get_signal_by_name("GearPosition")
        .choices.values()
    )
    sources = _generated_sources(monkeypatch, evil.can.db, evil.signals)
    assert sources
    for source in sources:
        _assert_numbers_only(source)
        assert "os" not in source.split()


def test_metrics_bind_localhost_unless_configured():
    assert MetricsSettings().address == "127.0.0.1"
    assert parse_metrics(parse_yaml("metrics: {}", "t.yaml").section("metrics")).address == (
        "127.0.0.1"
    )
    assert load_config(default_config_path()).metrics.address == "127.0.0.1"
    assert load_config(REPO / "configs" / "jaguar-xkr.yaml").metrics.address == "127.0.0.1"
    # and only an IP address is accepted (no host names that could resolve elsewhere)
    with pytest.raises(ValueError, match="expected an IP address"):
        parse_metrics(parse_yaml("metrics: {address: example.com}", "t.yaml").section("metrics"))
