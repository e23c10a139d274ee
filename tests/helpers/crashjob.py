"""A job that kills its own worker process (SIGKILL): what a segfault or an OOM kill looks like."""

import os
import signal


def crash(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGKILL)
