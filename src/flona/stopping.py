"""Training that survives being stopped, and resumes where it stopped.

Whatever ends a training early (``trainer.max_steps``, ``trainer.max_time``, early stopping, Ctrl-C / SIGINT,
SIGTERM, the pre-emption signal of a SLURM job) ends it at a step boundary with ``checkpoints/last.ckpt``
holding that step; ``flona.train`` then writes ``train_metrics.json`` with what was measured. ``ckpt_path=last``
resumes from it, and the resumed run ends with the weights an uninterrupted run ends with:

- ``StopAndResume`` (a Lightning callback) takes SIGINT, SIGTERM and the requeue signal (SIGUSR1, and
  submitit's own pre-emption signal where submitit handles one) for the length of the fit: the first one asks the
  run to stop after the step in progress (a second Ctrl-C stops at once, without a checkpoint). After every step
  (after the LightningModule's own ``on_train_batch_end``, which updates the EMA weights and which Lightning runs
  after the callbacks') it decides, the same on every DDP rank, whether training ends here: it does for a signal,
  for ``max_steps`` reached, and for a stop asked of the trainer (``max_time``). After a signal in the middle of
  an epoch it writes ``last.ckpt`` and raises ``TrainingStopped``, so that no validation the uninterrupted run
  would not do runs; a limit in the middle of an epoch lets Lightning end the run as it does (epoch-end hooks,
  ``on_train_end``), and ``last.ckpt`` gets the state of that step, taken there; at the end of an epoch the epoch
  ends as scheduled (its validation and checkpoint) and training stops there. A training that ends for any
  reason leaves ``last.ckpt`` at its last step.
- Checkpoints carry the global random state (torch, CUDA, numpy, Python) as it was when they were written; a
  resumed run restores it right before its first step, which is where the uninterrupted run stood.
- ``ResumableLoader``: the training loader's position within the epoch travels in the checkpoint; a run resumed
  in the middle of an epoch reads, and drops, the batches of that epoch already trained on (at most one epoch of
  loading; resume with the same data settings). Its iterators
  draw their worker seeds and shuffling from generators of their own, seeded per epoch, so that they do not
  depend on how often the loader was iterated or on the global random state.

On SLURM (``SLURMEnvironment(auto_requeue=True, requeue_signal=SIGUSR1)``, the plugin ``flona.train`` adds there)
the requeue signal, once ``last.ckpt`` is written, requeues the job (``scontrol requeue``, or submitit's own
requeue when submitit launched the job), and the requeued job resumes from ``last.ckpt``.
"""

from __future__ import annotations

import io
import os
import random
import signal
import subprocess
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, Timer
from torch.utils.data import DataLoader, RandomSampler

from flona.io import atomic_write_bytes

STATE_VERSION = 1
REQUEUE_SIGNALS = ("SIGUSR1", "SIGUSR2")  # the first always; the other where a handler (submitit's) is set


class TrainingStopped(BaseException):
    """Raised out of ``trainer.fit`` once a training stopped in the middle of an epoch has written ``last.ckpt``."""

    def __init__(self, reason: str, signum: int | None = None):
        super().__init__(reason)
        self.reason, self.signum = reason, signum


# ------------------------------------------------------------------ random state, as plain tensors and numbers
def collect_rng() -> dict:
    """The global random state of torch, CUDA (when initialised), numpy and Python, in types a ``weights_only``
    checkpoint load accepts."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, state, gauss_next = random.getstate()
    out = {"torch": torch.get_rng_state(),
           "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                     "has_gauss": int(has_gauss), "gauss": float(gauss)},
           "python": {"version": int(version), "state": torch.tensor(state, dtype=torch.int64), "gauss": gauss_next}}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def restore_rng(state: dict) -> None:
    """Set the global random state ``collect_rng`` returned."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["state"].tolist()), p["gauss"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _derived_seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts]).generate_state(1, np.uint64)[0] >> 1)


# ------------------------------------------------------------------ the training loader
class ResumableLoader(DataLoader):
    """A training ``DataLoader`` that resumes within an epoch (``wrap`` turns a loader into one).

    ``position()`` (the callback's) gives (epoch, batches already trained in it) of the checkpoint a run resumed
    from; an iterator of the loader made in that epoch drops that many batches before its first. It is read at
    every iteration, not handed over by Lightning's loader-state protocol, because Lightning may build and iterate
    the loader before it restores the loops (to count the steps of a learning-rate schedule). ``state_dict``
    reports the position too (the protocol's checkpoint entry). Every iterator starts its generators (the worker
    seeds', a shuffling sampler's) from the same state per epoch."""

    _trainer = None
    _position: Callable[[], tuple[int, int] | None] | None = None
    _generators: list = []

    @classmethod
    def wrap(cls, loader: DataLoader, trainer, seed: int,
             position: Callable[[], tuple[int, int] | None] | None = None) -> DataLoader:
        if not isinstance(loader, DataLoader) or type(loader) not in (DataLoader, cls):
            return loader  # a loader of another kind keeps its own behaviour
        loader.__class__ = cls
        loader._trainer, loader._position = trainer, position
        rank = getattr(trainer, "global_rank", 0)
        if loader.generator is None:  # the worker seeds would come from the global random state
            loader.generator = torch.Generator().manual_seed(_derived_seed(seed, rank, 0x10AD))
        gens = [loader.generator]
        sampler = loader.sampler
        if isinstance(sampler, RandomSampler):
            if sampler.generator is None:  # it would draw its seed from the global random state
                sampler.generator = torch.Generator().manual_seed(_derived_seed(seed, rank, 0x5A3E))
            if sampler.generator is not loader.generator:
                gens.append(sampler.generator)
        epoch = int(getattr(trainer, "current_epoch", 0))
        loader._generators = [(g, g.get_state(), g.initial_seed(), epoch) for g in gens]
        return loader

    def _reset_generators(self, epoch: int) -> None:
        for g, state, seed, made_in in self._generators:
            if epoch == made_in:
                g.set_state(state)
            else:  # a loader kept across epochs: a new draw every epoch
                g.manual_seed(_derived_seed(seed, epoch))

    def __iter__(self):
        trainer = self._trainer
        epoch = int(trainer.current_epoch) if trainer is not None else 0
        if self._generators:
            self._reset_generators(epoch)
        iterator = super().__iter__()
        resumed = self._position() if self._position is not None else None
        if resumed is not None and resumed[0] == epoch:
            for _ in range(resumed[1]):  # trained on before the run stopped
                next(iterator)
        return iterator

    def state_dict(self) -> dict:
        return _position_of(self._trainer) if self._trainer is not None else {}

    def load_state_dict(self, state: dict) -> None:
        """Nothing: the position comes from the callback's state, which Lightning restores earlier."""


def _position_of(trainer) -> dict:
    """{"epoch", "batches"}: the epoch in progress and the batches trained in it (0 once the epoch is whole: a
    resumed run starts the next one)."""
    batches = int(trainer.fit_loop.epoch_loop.batch_progress.current.processed)
    return {"epoch": int(trainer.current_epoch), "batches": 0 if batches >= trainer.num_training_batches else batches}


# ------------------------------------------------------------------ the callback
def _signal_name(signum: int | None) -> str:
    return signal.Signals(signum).name if signum else "signal"


class StopAndResume(Callback):
    """Stops training at step boundaries and writes ``last.ckpt`` there; restores the random state on resume
    (module docstring). ``last_path``: the run's ``checkpoints/last.ckpt``; ``seed``: the run's seed (the
    loaders' generators); ``saved_steps``: ``{path: global step}`` of the checkpoints written so far (the
    checkpoint writer's record); ``requeue``: requeue the SLURM job after the requeue signal."""

    def __init__(self, last_path: str | Path, seed: int = 0, saved_steps: dict | None = None,
                 requeue_signal: int = signal.SIGUSR1, requeue: bool = False):
        self.last_path = Path(last_path)
        self.seed = int(seed)
        self.saved_steps = saved_steps if saved_steps is not None else {}
        self.requeue_signal, self.requeue = int(requeue_signal), bool(requeue)
        self.requested: int | None = None  # the first stop signal received
        self.stopped_by: str | None = None  # why training ended (set when it ends)
        self.signum: int | None = None  # the signal that ended it, if one did
        self.measured: dict | None = None  # the metrics when a signal stopped training mid-epoch
        self._pending: bytes | None = None  # the checkpoint of the step a limit stopped at, written at the end
        self._previous: dict[int, object] = {}
        self._restore: dict | None = None
        self.resume_position: tuple[int, int] | None = None  # (epoch, batches trained in it) resumed from
        self._trainer = None
        self._wrapped = None

    @property
    def state_key(self) -> str:
        return "StopAndResume"

    # --- signals -------------------------------------------------------------------------------------------
    def stop_signals(self) -> list[int]:
        sigs = [signal.SIGINT, signal.SIGTERM, self.requeue_signal]
        for name in REQUEUE_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None and sig not in sigs and callable(signal.getsignal(sig)):
                sigs.append(sig)  # someone (submitit) handles it: the run saves first
        return sigs

    def _on_signal(self, signum, frame) -> None:
        if self.requested is not None:
            if signum == signal.SIGINT:  # a second Ctrl-C: at once
                raise KeyboardInterrupt
            return
        self.requested = signum
        note = (f"\n{_signal_name(signum)}: training stops after this step and writes {self.last_path} "
                "(Ctrl-C again stops at once, without it)\n")
        try:  # not print: the handler may have interrupted a write to sys.stderr
            os.write(2, note.encode())
        except OSError:
            pass

    def _install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in self.stop_signals():
            signal.signal(sig, self._on_signal)

    @contextmanager
    def handling_signals(self) -> Iterator[None]:
        """The stop signals handled by this callback for the length of the block (around ``trainer.fit``); the
        handlers there before are remembered (submitit's is called once the checkpoint is written) and put back."""
        main = threading.current_thread() is threading.main_thread()
        if main:
            self._previous = {sig: signal.getsignal(sig) for sig in self.stop_signals()}
            self._install()  # before the trainer's own: it then leaves the requeue signal to this callback
        try:
            yield
        finally:
            if main:
                for sig, handler in self._previous.items():
                    signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
            self._unwrap()  # Lightning calls no teardown hook after an exception

    def requeue_job(self) -> str | None:
        """After the requeue signal stopped training: hand over to the handler that was there (submitit's requeue,
        which exits) or requeue the SLURM job with ``scontrol``; returns what was done, or None."""
        if self.signum is None or self.signum == signal.SIGINT or self.signum == signal.SIGTERM:
            return None
        previous = self._previous.get(self.signum)
        if callable(previous):
            previous(self.signum, None)
            return "handed to the job's own pre-emption handler"
        if not self.requeue or self._trainer is None or not self._trainer.is_global_zero:
            return None
        job = os.environ.get("SLURM_JOB_ID")
        if os.environ.get("SLURM_ARRAY_JOB_ID") and os.environ.get("SLURM_ARRAY_TASK_ID"):
            job = f"{os.environ['SLURM_ARRAY_JOB_ID']}_{os.environ['SLURM_ARRAY_TASK_ID']}"
        if not job:
            return None
        result = subprocess.call(["scontrol", "requeue", job])
        return f"requeued SLURM job {job}" if result == 0 else f"scontrol requeue {job} failed ({result})"

    # --- Lightning hooks ---------------------------------------------------------------------------------------
    def setup(self, trainer, pl_module, stage: str) -> None:
        self._trainer = trainer
        if stage != "fit" or self._wrapped is not None:
            return
        own = pl_module.on_train_batch_end

        def on_train_batch_end(outputs, batch, batch_idx):
            own(outputs, batch, batch_idx)
            self._after_step(trainer, batch_idx)

        pl_module.on_train_batch_end = on_train_batch_end  # after the module's own hook (its EMA update)
        self._wrapped = pl_module

    def teardown(self, trainer, pl_module, stage: str) -> None:
        self._unwrap()

    def _unwrap(self) -> None:
        if self._wrapped is not None:
            self._wrapped.__dict__.pop("on_train_batch_end", None)
            self._wrapped = None

    def on_train_start(self, trainer, pl_module) -> None:
        self._install()  # over the trainer's SIGTERM handler, which would end the run without a checkpoint

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._restore is not None:  # where the interrupted run stood when it wrote the checkpoint
            restore_rng(self._restore)
            self._restore = None

    def _agreed_signal(self, trainer) -> int | None:
        signum = self.requested or 0
        if trainer.world_size > 1:  # every rank stops at the same step (the signal may reach one of them)
            value = torch.tensor(signum, device=trainer.strategy.root_device)
            signum = int(trainer.strategy.reduce(value, reduce_op="max").item())
        return signum or None

    def _why_stopping(self, trainer, signum: int | None) -> str | None:
        if signum is not None:
            return _signal_name(signum)
        if trainer.max_steps not in (None, -1) and trainer.global_step >= trainer.max_steps:
            return "max_steps"
        if trainer.should_stop:
            timer = next((c for c in trainer.callbacks if isinstance(c, Timer)), None)
            remaining = timer.time_remaining() if timer is not None else None
            return "max_time" if remaining is not None and remaining <= 0 else "should_stop"
        return None

    def _after_step(self, trainer, batch_idx: int) -> None:
        if trainer.fast_dev_run or trainer.sanity_checking:
            return
        signum = self._agreed_signal(trainer)
        reason = self._why_stopping(trainer, signum)
        if reason is None:
            return
        self.stopped_by, self.signum = reason, signum
        if batch_idx + 1 >= trainer.num_training_batches:  # the epoch's last step: it ends as scheduled
            if signum is not None:
                trainer.should_stop = True
            return
        if signum is not None:  # a signal: out at once, without the validation an uninterrupted run would not do
            self.measured = dict(trainer.callback_metrics)  # with this step's (the trainer has not taken them yet)
            self._save(trainer)
            raise TrainingStopped(reason, signum)
        # a limit (max_steps, max_time): the run ends as Lightning ends it (epoch-end hooks, for max_time a
        # validation, a checkpoint that takes the epoch for complete); on_train_end then writes this step's state
        # (serialised now: callbacks keep live objects in their state, which the validation may still change)
        checkpoint = trainer._checkpoint_connector.dump_checkpoint(weights_only=False)
        buffer = io.BytesIO()
        if trainer.is_global_zero:
            torch.save(checkpoint, buffer)
        self._pending = buffer.getvalue()

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        signum = self._agreed_signal(trainer)  # one that came during the epoch's validation: stop after this epoch
        if signum is not None and not trainer.fast_dev_run:
            self.stopped_by, self.signum = _signal_name(signum), signum
            trainer.should_stop = True

    def on_train_end(self, trainer, pl_module) -> None:
        if trainer.fast_dev_run:
            return
        if self.stopped_by is None:
            self.stopped_by = self._why_stopping(trainer, None) or "max_epochs"
            if self.stopped_by == "should_stop":
                self.stopped_by = "early_stopping"
        if self._pending is not None:  # the step a limit stopped at, as it was then (nothing trained since)
            if trainer.is_global_zero:
                atomic_write_bytes(self.last_path, self._pending)
            trainer.strategy.barrier("StopAndResume.on_train_end")
            self._pending = None
            return
        current = self.saved_steps.get(os.path.realpath(self.last_path)) == trainer.global_step
        if trainer.world_size > 1:
            current = trainer.strategy.broadcast(current, src=0)
        if not current:  # last.ckpt is written at the end of validated epochs; this end was not one
            self._save(trainer)

    def _save(self, trainer) -> None:
        trainer.save_checkpoint(self.last_path, weights_only=False)

    def state_dict(self) -> dict:
        state = {"version": STATE_VERSION, "rng": collect_rng()}
        if self._trainer is not None:
            state["position"] = _position_of(self._trainer)
        return state

    def load_state_dict(self, state_dict: dict) -> None:
        if state_dict.get("version") == STATE_VERSION:
            self._restore = state_dict["rng"]
            position = state_dict.get("position")
            if position is not None:
                self.resume_position = (int(position["epoch"]), int(position["batches"]))

    # --- the loader ------------------------------------------------------------------------------------------
    def attach(self, datamodule, trainer) -> None:
        """Make the training loaders of ``datamodule`` resumable (``ResumableLoader``)."""
        build: Callable = datamodule.train_dataloader
        seed = self.seed

        def train_dataloader():
            return ResumableLoader.wrap(build(), trainer, seed, position=lambda: self.resume_position)

        datamodule.train_dataloader = train_dataloader
