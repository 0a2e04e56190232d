"""`uaicrl train ARGS`, SIGKILLed inside the checkpoint write of iteration K (for tests/test_faults.py).

    python tests/kill_in_checkpoint.py K arrays|digest train ARGS...

arrays: as soon as orbax's save of K returns, while its threads still write the arrays into
`K.orbax-checkpoint-tmp` (the manager saves asynchronously); digest: once those arrays are final,
before the digest file beside them is written. Exits 3 without killing if the arrays of K were
already final at the `arrays` point, so that a kill outside the write cannot pass for one inside.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import orbax.checkpoint as ocp

from uaicrl_jax.runner import cli


def main() -> None:
    kill_at, point, argv = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
    save, wait = ocp.CheckpointManager.save, ocp.CheckpointManager.wait_until_finished
    saving = []

    def killing_save(self, step, *args, **kwargs):
        result = save(self, step, *args, **kwargs)
        saving.append(step)
        if step == kill_at and point == "arrays":
            if (Path(self.directory) / str(step)).exists():
                sys.exit(3)
            os.kill(os.getpid(), signal.SIGKILL)
        return result

    def killing_wait(self):
        wait(self)
        if saving and saving[-1] == kill_at and point == "digest":
            os.kill(os.getpid(), signal.SIGKILL)

    ocp.CheckpointManager.save, ocp.CheckpointManager.wait_until_finished = killing_save, killing_wait
    sys.exit(cli.main(argv))


if __name__ == "__main__":
    main()
