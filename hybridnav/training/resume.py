"""Where a run continues from: ``train.resume`` (null, ``auto`` or a checkpoint path) read against the run
directory.

``auto`` continues from the run directory's own ``checkpoints/last.pt`` when there is one and starts fresh
otherwise, so the same command (a requeued Slurm job, a rerun after a crash) picks a run up where it
stopped. A run that continues from a checkpoint of its own run directory continues *in place*: the same
TensorBoard event stream and CSV files (what was logged after the checkpoint's frame is dropped, so no
step appears twice) and the same ``best.pt``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: ``train.resume`` value that continues from ``<run dir>/checkpoints/last.pt`` when it exists.
AUTO = "auto"
#: The checkpoint written every ``train.checkpoint_every`` frames, at the end and on a stop signal.
LAST = Path("checkpoints") / "last.pt"


@dataclass(frozen=True)
class ResumePlan:
    """What ``train.resume`` means for one run directory."""

    path: Path | None  #: the checkpoint to continue from; None: start fresh
    in_place: bool  #: the checkpoint is this run directory's own: continue its logs and best.pt
    auto: bool  #: ``train.resume=auto``


def plan_resume(resume: str | None, run_dir: str | Path) -> ResumePlan:
    """Read ``train.resume`` for ``run_dir``: None (fresh), ``auto`` (this run's ``last.pt`` if it exists,
    else fresh) or the path of a checkpoint (in place when it lies in ``run_dir/checkpoints``)."""
    run_dir = Path(run_dir)
    if resume is None:
        return ResumePlan(None, False, False)
    if resume == AUTO:
        last = run_dir / LAST
        return ResumePlan(last, True, True) if last.is_file() else ResumePlan(None, False, True)
    path = Path(resume)
    in_place = path.resolve().parent == (run_dir / LAST).parent.resolve()
    return ResumePlan(path, in_place, False)
