"""How MJX's constraint solver loops over its iterations: MJX's own `while_loop`, or a fixed-length scan.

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

`solver_loop(name)` is a context manager that puts the chosen solve in MJX's place while a step is
traced; the choice lands in the compiled program, and nothing changes outside the block.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import jax
import jax.numpy as jnp
import mujoco
from mujoco.mjx._src import math as mjx_math
from mujoco.mjx._src import solver as mjx_solver
from mujoco.mjx._src.types import Data, DisableBit, Model, SolverType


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


@contextlib.contextmanager
def solver_loop(name: str) -> Iterator[None]:
    """Trace MJX steps inside this block with the solver loop `name`, one of `envs.SOLVER_LOOPS` (checked
    where the task is made: `envs.mujoco_tasks.make_mujoco_task`)."""
    if name == "while":
        yield
        return
    original = mjx_solver.solve
    mjx_solver.solve = lambda m, d: solve_by_scan(m, d, unroll=name == "unrolled")
    try:
        yield
    finally:
        mjx_solver.solve = original
