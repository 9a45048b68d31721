"""Requeue after the pre-timeout signal: hand a job stopped by SIGUSR2 to the scheduler's own handler.

Under ``hydra/launcher=slurm`` (hydra-submitit-launcher) a job runs inside submitit, which installs its
checkpoint-and-requeue handler for SIGUSR2 before the task starts. Slurm sends SIGUSR2
``signal_delay_s`` before the time limit; the training loop catches it (:class:`StopRequest` in
:mod:`hybridnav.training.trainer`), finishes the batch and writes ``checkpoints/last.pt``. Then
:func:`hand_over` passes the signal on to submitit's handler, which pickles the launcher's resubmission
(``BaseSubmititLauncher.checkpoint``: the same job, the same overrides, the same job directory), requeues
the job (``scontrol requeue``; the local executor restarts it) and exits. The requeued job starts in the
same job directory and, with ``train.resume=auto``, continues from that ``last.pt`` in place.

Outside a scheduler SIGUSR2 has no handler of its own and nothing is handed over: ``train.py`` exits
with 140 as for any stop signal.
"""

from __future__ import annotations

import logging
import signal

from hybridnav.training.resume import AUTO

log = logging.getLogger("hybridnav.train")

#: The pre-timeout signal that Slurm sends through submitit (``--signal=USR2@signal_delay_s``).
REQUEUE_SIGNAL = signal.SIGUSR2


def hand_over(stopped_by: str | None, resume: str | None) -> bool:
    """After a run stopped by ``stopped_by`` wrote its checkpoint: call the handler that was installed for
    the pre-timeout signal before the run (submitit's checkpoint-and-requeue), if any. Returns False when
    there is none or when ``train.resume`` (``resume``) is not ``auto`` (a requeued job would start
    over); submitit's handler itself does not return (it exits after the requeue)."""
    if stopped_by != REQUEUE_SIGNAL.name:
        return False
    handler = signal.getsignal(REQUEUE_SIGNAL)
    if not callable(handler):  # SIG_DFL / SIG_IGN: no scheduler is waiting for it
        return False
    if resume != AUTO:
        log.warning(
            "%s: the job is not requeued: train.resume is %r, so the requeued job would start over; "
            "pass train.resume=auto to continue it in place",
            stopped_by, resume,
        )  # fmt: skip
        return False
    log.info("%s: checkpoint written; handing the job to the scheduler's requeue", stopped_by)
    handler(REQUEUE_SIGNAL, None)
    return True
