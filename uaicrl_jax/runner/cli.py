"""The `uaicrl` command line: `uaicrl train ...`, `uaicrl expert ...`, `uaicrl sweep SPEC ...`,
`uaicrl report DIR ...`, `uaicrl import-demos FILE --env TASK --out FILE`, `uaicrl export-constraint
RUN --out FILE` and `uaicrl bench env|train|icrl ...`.

This module parses the command line without starting JAX (`uaicrl --help` answers at once); what
each command does is `runner.commands`. Every run goes to one loop (`runner.train`) with one config
(`config.TrainConfig`): on a tabular task the Gridworld settings, on a continuous one the task's
preset (`presets.preset`: the forward solver alone for a method that learns no cost, the ICRL loop
for one that does), then the flags and --set.
"""

from __future__ import annotations

import sys

import envs
from uaicrl_jax.runner.parser import build_parser


def main(argv: list[str] | None = None) -> int:
    envs.use_plain_cpu_scheduler()
    args = build_parser().parse_args(argv)
    from uaicrl_jax.runner import commands  # JAX and the rest start here, after the arguments parsed

    try:
        return commands.run(args)
    except commands.USER_ERRORS as error:
        print(f"uaicrl: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the file system refused: read-only, full, missing folder
        where = f" {error.filename!r}" if error.filename else ""
        print(f"uaicrl: error: could not write or read{where}: {error.strerror or error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
