"""Imported by the batch's forkserver only (LocalPool's preload list), nowhere else.

The forkserver then has the pipeline imported once for every worker it forks (numpy,
cantools, pyarrow, gradientd), and dies with the batch that started it
(gradientd.fleet.lifeline): its parent is the batch, and when that dies the kernel
kills it, even while workers it forked still hold its liveness pipe open.
"""

from __future__ import annotations

import os

import gradientd.fleet.worker
import gradientd.replay
from gradientd.fleet.lifeline import ORPHANED_EXIT, die_with_parent

__all__ = ["gradientd"]

if die_with_parent() and os.getppid() == 1:  # the batch died before we asked
    os._exit(ORPHANED_EXIT)
