"""MuJoCo models of the five constrained tasks: gymnasium's model files, the benchmark's fixes,
and the solver settings of the two physics modes.

The model files are read at run time from the installed `gymnasium` package (its MuJoCo assets are
the gym models of the ICRL benchmark; reference_environments.md §6):
- HalfCheetah: stock `half_cheetah.xml`; its deprecated `settotalmass="14"` is applied with
  `mj_setTotalmass` + `mj_setConst` instead (the same model, no warning).
- Ant: stock `ant.xml` (the benchmark's `ant_circle.xml` only adds a visual wall without collisions).
- Walker: gymnasium's local-coordinate `walker2d.xml` (MuJoCo 4 rejects gym's `coordinate="global"`);
  it keeps RK4 and the 0.9 / 1.9 foot frictions.
- Swimmer: gymnasium's `swimmer.xml` has no `collision="predefined"` and every geom has
  contype = conaffinity = 0, so nothing touches the floor; contacts are also disabled explicitly.
- Biased Pendulum: stock `inverted_pendulum.xml`.

Physics modes: "faithful" keeps the model file's solver settings (Newton, 100 iterations, 50
line-search iterations); "fast" caps them (`FAST_SOLVER`); "I/L" (e.g. "16/16") caps them at I
solver and L line-search iterations. docs/benchmarks.md gives the measured deviation of each from
faithful per task (`python -m envs.physics_check --fast-vs-faithful [--modes fast 8/8 16/16]`).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import re
from pathlib import Path

import mujoco

PHYSICS_MODES = ("faithful", "fast")  # and "I/L", the solver capped at I iterations, L of line search
FAST_SOLVER = {"iterations": 4, "ls_iterations": 6}  # the fast settings (Brax uses 4 iterations)


def solver_caps(physics: str) -> dict[str, int] | None:
    """The solver caps {iterations, ls_iterations} of a physics mode: None for faithful (the model
    file's own), `FAST_SOLVER` for fast, I and L of "I/L"; ValueError naming the modes otherwise."""
    if physics == "faithful":
        return None
    if physics == "fast":
        return dict(FAST_SOLVER)
    caps = re.fullmatch(r"([1-9][0-9]*)/([1-9][0-9]*)", physics) if isinstance(physics, str) else None
    if caps is None:
        raise ValueError(
            f"physics={physics!r} is not one of {', '.join(PHYSICS_MODES)} or ITERATIONS/LS_ITERATIONS (two "
            "positive integers, e.g. 16/16)"
        )
    return {"iterations": int(caps[1]), "ls_iterations": int(caps[2])}


@dataclasses.dataclass(frozen=True)
class ModelFile:
    """Which gymnasium asset a task uses and how the benchmark steps it."""

    asset: str
    frame_skip: int
    total_mass: float | None = None  # replaces a deprecated `settotalmass` compiler attribute
    disable_contacts: bool = False


MODEL_FILES = {
    "blocked-halfcheetah": ModelFile("half_cheetah.xml", frame_skip=5, total_mass=14.0),
    "blocked-ant": ModelFile("ant.xml", frame_skip=5),
    "blocked-walker": ModelFile("walker2d.xml", frame_skip=4),
    "blocked-swimmer": ModelFile("swimmer.xml", frame_skip=4, disable_contacts=True),
    "biased-pendulum": ModelFile("inverted_pendulum.xml", frame_skip=2),
}


def asset_text(asset: str) -> str:
    """The XML text of one of gymnasium's MuJoCo model files."""
    package = importlib.util.find_spec("gymnasium")  # located, not imported (its MuJoCo module needs extras)
    if package is None or package.origin is None:  # pragma: no cover - gymnasium is a dependency
        raise RuntimeError("the MuJoCo tasks read their model files from gymnasium, which is not installed")
    return (Path(package.origin).parent / "envs" / "mujoco" / "assets" / asset).read_text()


def load_model(task: str, physics: str = "faithful") -> mujoco.MjModel:
    """The compiled MuJoCo model of `task` with the solver settings of `physics`."""
    if task not in MODEL_FILES:
        raise ValueError(f"unknown MuJoCo task {task!r}; available: {', '.join(MODEL_FILES)}")
    caps = solver_caps(physics)
    spec = MODEL_FILES[task]
    text = asset_text(spec.asset)
    if spec.total_mass is not None:
        text = re.sub(r'\s*settotalmass="[^"]*"', "", text)
    model = mujoco.MjModel.from_xml_string(text)
    if spec.total_mass is not None:
        mujoco.mj_setTotalmass(model, spec.total_mass)
        mujoco.mj_setConst(model, mujoco.MjData(model))  # recompute what depends on the masses
    if spec.disable_contacts:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    if caps is not None:
        model.opt.iterations, model.opt.ls_iterations = caps["iterations"], caps["ls_iterations"]
    return model
