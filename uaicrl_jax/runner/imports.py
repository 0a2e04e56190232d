"""User code run before a command or a sweep: `uaicrl --import FILE|MODULE`, a spec's `imports`.
What it registers (`envs.register`, `constraints.register`) is then named like the built-in tasks."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from uaicrl_jax.config import ConfigError


def import_file(path: Path) -> None:
    """Run the .py file at `path` as a module, once per process: not again when it has run (by an
    earlier --import, or imported under its package's name: its classes stay the ones registered)."""
    resolved = str(path.resolve())
    if any(getattr(module, "__file__", None) == resolved for module in list(sys.modules.values())):
        return
    name = "uaicrl_import_" + hashlib.sha256(resolved.encode()).hexdigest()[:12]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def load_imports(sources: list[str], where: str = "--import") -> None:
    """Run each source: a .py file or a module by name; one that is not there is refused in one
    sentence that starts with `where` (the flag, or the spec that lists it)."""
    for source in sources:
        if source.endswith(".py"):
            if not Path(source).is_file():
                raise ConfigError(f"{where} {source!r}: no such file")
            import_file(Path(source))
            continue
        try:
            importlib.import_module(source)
        except ModuleNotFoundError as error:
            if not source.startswith(error.name or "?"):  # a module that the imported one needs is missing
                raise
            raise ConfigError(f"{where} {source!r}: no module of that name (give a .py file or a module)") from None
