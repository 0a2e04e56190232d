"""The package layout: no import circle between the project's modules, and importing the library
changes nothing about the process (XLA_FLAGS) and prints nothing."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("uaicrl_jax", "envs", "experiments")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    return {module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def imports_of(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that `path` imports anywhere (at the top or inside a function)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}  # `from package import module`
    return {name for name in found if name in modules}


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports_of(path, modules) - {name} for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of `graph` (a list of modules, first == last), or None."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node], _ = "open", stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        state[node], _ = "done", stack.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_module_imports_back_into_a_module_that_imports_it():
    """A package's __init__ importing its own submodules is the usual form; a submodule importing
    its parent package is then the only kind of edge allowed to close a loop, and there is none."""
    graph = import_graph()
    assert "uaicrl_jax.icrl_continuous" in graph["uaicrl_jax.programs"]
    assert find_cycle(graph) is None, f"import circle: {' -> '.join(find_cycle(graph))}"


def test_each_layer_imports_only_the_layers_below_it():
    """envs < uaicrl_jax < uaicrl_jax.runner < experiments (docs/architecture.md); the one exception
    is the physics check, a command of envs that rolls episodes out with uaicrl_jax.rollout."""
    layers = ("envs", "uaicrl_jax", "uaicrl_jax.runner", "experiments")

    def layer(name: str) -> int:
        return max(i for i, prefix in enumerate(layers) if name == prefix or name.startswith(prefix + "."))

    upward = {(a, b) for a, deps in import_graph().items() for b in deps if layer(b) > layer(a)}
    assert upward == {("envs.physics_check", "uaicrl_jax.rollout")}


def test_importing_the_library_leaves_xla_flags_alone_and_prints_nothing():
    """Every module of envs and uaicrl_jax imported with MuJoCo Warp absent (as on most machines):
    XLA_FLAGS as it was (the CLI and the experiments set the CPU scheduler flag at their entry) and
    nothing on stdout (MJX prints a notice when it cannot import warp)."""
    names = [name for name in project_modules() if not name.startswith("experiments")]
    script = (
        "import os, sys, importlib\n"
        "sys.modules['warp'] = None\n"
        "before = os.environ.get('XLA_FLAGS')\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "assert os.environ.get('XLA_FLAGS') == before, os.environ.get('XLA_FLAGS')\n"
    )
    environment = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=environment, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == ""


def mermaid(graph: dict[str, set[str]]) -> str:
    """The import graph of the library (experiments left out) as a Mermaid flowchart, one box per
    package; an arrow a --> b says a imports b."""
    library = {name: deps for name, deps in graph.items() if not name.startswith("experiments")}
    packages: dict[str, list[str]] = {}
    for name in sorted(library):
        packages.setdefault(name.rsplit(".", 1)[0] if "." in name else name, []).append(name)
    lines = ["flowchart LR"]
    for package, names in packages.items():
        lines += [f"  subgraph pkg_{package.replace('.', '_')} [{package}]"]
        lines += [*(f"    {n.replace('.', '_')}[{n}]" for n in names), "  end"]
    lines += [f"  {a.replace('.', '_')} --> {b.replace('.', '_')}" for a in sorted(library) for b in sorted(library[a])]
    return "\n".join(lines)


if __name__ == "__main__":  # python -m tests.test_layout: the graph that docs/architecture.md shows
    print(mermaid(import_graph()))


def test_the_command_line_parses_without_starting_jax():
    """`uaicrl --help` and a command's parsing import neither JAX nor the heavy modules: they start
    only once a command runs (`runner.commands`); `import envs` (its registry) does not either."""
    script = (
        "import sys\n"
        "from uaicrl_jax.runner.cli import build_parser\n"
        "parser = build_parser()\n"
        "parser.format_help()\n"
        "parser.parse_args(['train', '--env', 'highway', '--method', 'uaicrl'])\n"
        "heavy = sorted(m for m in ('jax', 'flax', 'optax', 'matplotlib', 'mujoco') if m in sys.modules)\n"
        "print(','.join(heavy))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == ""
