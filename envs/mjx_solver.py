"""How MJX's constraint solver and its line search loop: MJX's own loops, or the same steps looped otherwise.

MJX (mujoco-mjx 3.17) runs the Newton/CG iterations of `mjx._src.solver.solve` in a `lax.while_loop`
that stops once the improvement or the gradient falls below `opt.tolerance`. On a GPU the host
decides every iteration of such a loop (a device-to-host copy of its predicate), which a small
batch of environments, whose step is bound by latency rather than by arithmetic, pays for; with a
fixed trip count it does not. Measured on an H100 (docs/benchmarks.md): 40 HalfCheetah envs step in
5.27 ms with "while", 4.98 with "scan", 4.66 with "unrolled" (which compiles 4x longer), so the
predicate is a small part of the step's latency. `envs.SOLVER_LOOPS`:

- "while": MJX's solver as it is.
- "scan": the same iterations as a `lax.scan` of `opt.iterations` steps, each a no-op once the
  tolerance test says stop (as MJX does for its line search): under `vmap` the while loop already
  runs every env to the batch's last iteration with the finished ones masked, so the numbers are
  the same, bit for bit (tests/test_mujoco_tasks.py).
- "unrolled": that scan unrolled into straight-line code (a longer compile; XLA fuses across
  iterations, so the rounding, not the method, differs from "while").

Inside each iteration MJX's line search is a `lax.scan` of `opt.ls_iterations` steps that turn into
no-ops once the search has converged (MJX writes it so for reverse-mode autodiff). Under `vmap` a
no-op still computes its step and selects the old value, so every env pays all `ls_iterations`
steps (50 in the faithful model files, 6 in "fast") whether it needed two or fifty.
`envs.LINE_SEARCHES`:

- "scan": MJX's line search as it is.
- "while": the same steps in a `lax.while_loop` on MJX's own stop test (which includes the
  `ls_iterations` cap), so a batch stops at its slowest env's last step: the same numbers, bit for
  bit (tests/test_mujoco_tasks.py), and no gradients through the physics (nothing here takes them).

MJX's RK4 integrator (4 of the 5 MuJoCo tasks) writes its three intermediate stages as a scan that
it unrolls, so a physics step holds four copies of `forward` (the stages' and the step's own). On
the CPU, where XLA's compile of those copies is most of a MuJoCo program's start-up, `rk4_by_scan`
runs the same stages as a rolled scan: one copy of the stage, the same tableau and arithmetic, a
different order of fusions and so the last bits of rounding. Measured on the 2-core CPU, a jitted
10-step program of 8 envs compiled in 28.6 / 18.7 s (Biased Pendulum), 50.4 / 33.9 s (Walker),
39.8 / 27.1 s (Swimmer), unrolled / rolled. On an accelerator, where a rolled loop may cost launch
latency per stage, MJX's unrolled stages stay.

`solver_loop(name, line_search)` is a context manager that puts the chosen solve and line search
(and on the CPU the rolled RK4) in MJX's place while a step is traced; the choice lands in the
compiled program, and nothing changes outside the block.
"""

from __future__ import annotations

import contextlib
import io
from typing import Any, Iterator

import jax
import jax.numpy as jnp
import mujoco

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints a notice when the optional MuJoCo Warp is absent
    from mujoco import mjx  # noqa: F401  (its package loads quietly here, before the imports below)
from mujoco.mjx._src import forward as mjx_forward  # noqa: E402
from mujoco.mjx._src import math as mjx_math  # noqa: E402
from mujoco.mjx._src import scan as mjx_scan  # noqa: E402
from mujoco.mjx._src import solver as mjx_solver  # noqa: E402
from mujoco.mjx._src.types import Data, DisableBit, Model, SolverType  # noqa: E402


def _keep_going(m: Model, d: Data, ctx: mjx_solver.Context) -> jax.Array:
    """MJX's test for another iteration, without the iteration cap (the scan's length is the cap)."""
    improvement = mjx_solver._rescale(m, d, ctx.prev_cost - ctx.cost)
    gradient = mjx_solver._rescale(m, d, mjx_math.norm(ctx.grad))
    return (improvement >= m.opt.tolerance) & (gradient >= m.opt.tolerance)


def _iteration(m: Model, d: Data, ctx: mjx_solver.Context) -> mjx_solver.Context:
    """One Newton (or Polak-Ribiere CG) iteration: line search, constraint update, new search direction."""
    ctx = mjx_solver._linesearch(m, d, ctx)
    previous_grad, previous_mgrad = ctx.grad, ctx.Mgrad
    ctx = mjx_solver._update_constraint(m, d, ctx)
    ctx = mjx_solver._update_gradient(m, d, ctx)
    if m.opt.solver == SolverType.NEWTON:
        search = -ctx.Mgrad
    else:
        beta = jnp.dot(ctx.grad, ctx.Mgrad - previous_mgrad)
        beta = jnp.maximum(0.0, beta / jnp.maximum(mujoco.mjMINVAL, jnp.dot(previous_grad, previous_mgrad)))
        search = -ctx.Mgrad + beta * ctx.search
    return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)


def _warm_start(m: Model, d: Data) -> Data:
    """The solver's starting acceleration: the warm start where it costs less than the smooth one."""
    if m.opt.disableflags & DisableBit.WARMSTART:
        return d.replace(qacc=d.qacc_smooth)
    warm = mjx_solver.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
    smooth = mjx_solver.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
    return d.replace(qacc=jnp.where(warm.cost < smooth.cost, d.qacc_warmstart, d.qacc_smooth))


def solve_by_scan(m: Model, d: Data, unroll: bool = False) -> Data:
    """MJX's `solve` with its iterations as a scan of `m.opt.iterations` masked steps."""
    d = _warm_start(m, d)

    def masked_iteration(ctx: mjx_solver.Context, _) -> tuple[mjx_solver.Context, None]:
        return jax.lax.cond(_keep_going(m, d, ctx), lambda c: _iteration(m, d, c), lambda c: c, ctx), None

    ctx = mjx_solver.Context.create(m, d)
    ctx, _ = jax.lax.scan(masked_iteration, ctx, None, length=m.opt.iterations, unroll=unroll)
    return d.tree_replace({"qfrc_constraint": ctx.qfrc_constraint, "qacc": ctx.qacc, "_impl.efc_force": ctx.efc_force})


def _line_search_by_while(cond_fun, body_fun, init_val, max_iter):
    """MJX's `_while_loop_scan` as a while loop: MJX's `cond_fun` itself stops at `max_iter`."""
    del max_iter
    return jax.lax.while_loop(cond_fun, body_fun, init_val)


def rk4_by_scan(m: Model, d: Data) -> Data:
    """MuJoCo's RK4 step with its three intermediate stages as a rolled `lax.scan`. Stage i starts from
    d's state moved by a_i dt along stage i-1's velocity, acceleration and activation rate (a = 1/2,
    1/2, 1 at times t + a dt), and `forward` gives its own; the step then advances d's state by the
    b-weighted (1, 2, 2, 1) / 6 mean of the four stages' rates (MJX's `_advance`)."""
    dt = m.opt.timestep

    def moved(qpos: jax.Array, qvel: jax.Array) -> jax.Array:  # qpos after dt at qvel (quaternions too)
        integrate = lambda types, q, v: mjx_forward._integrate_pos(types, q, v, dt=dt)  # noqa: E731
        return mjx_scan.flat(m, integrate, "jqv", "q", m.jnt_type, qpos, qvel)

    def stage(carry, tableau):
        total, (vel, acc, act_rate), data = carry
        a, b, time = tableau
        data = data.replace(qpos=moved(d.qpos, a * vel), qvel=d.qvel + a * acc * dt, act=d.act + a * act_rate * dt,
                            time=time)  # fmt: skip
        data = mjx_forward.forward(m, data)
        rates = (data.qvel, data.qacc, data.act_dot)
        return (jax.tree.map(lambda s, r: s + b * r, total, rates), rates, data), None

    a, b = jnp.diag(mjx_forward._RK4_A), jnp.asarray(mjx_forward._RK4_B)  # (3,), (4,)
    rates = (d.qvel, d.qacc, d.act_dot)
    total = jax.tree.map(lambda r: b[0] * r, rates)
    (total, _, last), _ = jax.lax.scan(stage, (total, rates, d), (a, b[1:], d.time + a * dt))
    vel, acc, act_rate = total
    data = last.replace(qpos=d.qpos, qvel=d.qvel, act=d.act, time=d.time)
    return mjx_forward._advance(m, data, act_rate, acc, vel)


@contextlib.contextmanager
def replaced(name: str, value: Any, module: Any = mjx_solver) -> Iterator[None]:
    """`module.<name>` (MJX's solver module by default) is `value` inside this block (MJX looks it up
    there when traced)."""
    original = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, original)


@contextlib.contextmanager
def solver_loop(name: str, line_search: str = "scan") -> Iterator[None]:
    """Trace MJX steps inside this block with the solver loop `name` (`envs.SOLVER_LOOPS`) and the
    line search `line_search` (`envs.LINE_SEARCHES`), both checked where the task is made
    (`envs.mujoco_tasks.make_mujoco_task`)."""
    with contextlib.ExitStack() as stack:
        if name != "while":
            stack.enter_context(replaced("solve", lambda m, d: solve_by_scan(m, d, unroll=name == "unrolled")))
        if line_search == "while":
            stack.enter_context(replaced("_while_loop_scan", _line_search_by_while))
        if jax.default_backend() == "cpu":
            stack.enter_context(replaced("rungekutta4", rk4_by_scan, mjx_forward))
        yield
