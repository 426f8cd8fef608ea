"""``RolloutEvaluation``: closed-loop rollouts of the policy being trained, every N epochs."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
from omegaconf import DictConfig, OmegaConf

from flona.config import to_dataclass


class RolloutEvaluation(L.Callback):
    """Drive the policy on a fixed subset of the validation scenes' episodes (never the test scenes': a checkpoint
    chosen by rollouts on them would be fitted to the numbers it is judged by) at the end of every
    ``every_n_epochs``-th validation (never in the sanity check), on rank 0; the metrics are broadcast so every
    rank logs them. The scenes are the datamodule's ``val`` split (``flona.data.splits``).

    Logs ``rollout/sr/tau_d=../tau_c=..``, ``rollout/spl/...``, mean collisions, a heat map of SR over the
    tau_d x tau_c grid and the first episodes' paths over their floor plans (TensorBoard and wandb).
    Files go to ``<out_dir>/epoch_<k>/`` in the evaluate layout. Every epoch runs the same episodes with the
    same seeds (``seed``, see ``flona.evaluation.rollout``), so epochs differ by the weights alone.
    """

    def __init__(self, out_dir: str, every_n_epochs: int = 5, max_episodes: int = 8,
                 num_samples: int = 4, batch_size: int = 8, protocol: DictConfig | dict | None = None,
                 pose: DictConfig | dict | None = None, plots: int = 4, seed: int = 0, policy_batch_size: int = 8,
                 bump_radius: float = 0.3, bump_weight: float = 50.0, metrics: DictConfig | dict | None = None):
        if every_n_epochs < 1 or max_episodes < 1:
            raise ValueError("RolloutEvaluation: every_n_epochs and max_episodes must be >= 1")
        self.out_dir, self.every_n_epochs = Path(out_dir), every_n_epochs
        self.max_episodes, self.num_samples, self.batch_size = max_episodes, num_samples, batch_size
        self.protocol_cfg = OmegaConf.create(protocol or {})
        self.pose_cfg = OmegaConf.create(pose or {"name": "gt"})
        self.plots, self.seed, self.policy_batch_size = plots, seed, policy_batch_size
        self.bump_radius, self.bump_weight = bump_radius, bump_weight
        self.metrics_cfg = OmegaConf.create(metrics or {})
        self._benchmark = None  # the validation episodes and their scenes, loaded on the first rollout

    def _due(self, trainer: L.Trainer) -> bool:
        return not trainer.sanity_checking and (trainer.current_epoch + 1) % self.every_n_epochs == 0

    def _rollouts(self, trainer: L.Trainer, pl_module, epoch: int) -> tuple[dict, Path]:
        from flona.evaluation.agents import FloDiffAgent
        from flona.evaluation.benchmark import load_benchmark
        from flona.evaluation.metrics import MetricsConfig
        from flona.evaluation.pose_sources import make_pose_source
        from flona.evaluation.protocol import RolloutProtocol
        from flona.evaluation.rollout import evaluate_episodes

        if self._benchmark is None:
            dataset = getattr(trainer.datamodule, "dataset", None)
            if dataset is None:
                raise ValueError("RolloutEvaluation needs a datamodule with the dataset of its splits (.dataset)")
            self._benchmark = load_benchmark(dataset, "val", self.max_episodes)
        bench = self._benchmark
        agent = FloDiffAgent(pl_module, context_size=pl_module.hparams.context_size,
                             image_size=pl_module.hparams.image_size, num_samples=self.num_samples,
                             device=pl_module.device, policy_batch_size=self.policy_batch_size,
                             bump_radius=self.bump_radius, bump_weight=self.bump_weight)
        run_dir = self.out_dir / f"epoch_{epoch:03d}"
        metrics = evaluate_episodes(agent, make_pose_source(self.pose_cfg), bench.episodes, bench.scenes,
                                    to_dataclass(RolloutProtocol, self.protocol_cfg, "rollout"), run_dir,
                                    bench.camera, method=f"epoch {epoch}", batch_size=self.batch_size,
                                    seed=self.seed, metrics=to_dataclass(MetricsConfig, self.metrics_cfg, "metrics"),
                                    resume=False, plots=self.plots)
        return metrics, run_dir

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self._due(trainer):
            return
        from flona.evaluation.results import scalars

        was_training = pl_module.training
        result = None
        if trainer.is_global_zero:
            result = self._rollouts(trainer, pl_module, trainer.current_epoch)
        pl_module.train(was_training)
        metrics, run_dir = trainer.strategy.broadcast(result, src=0)
        for name, value in scalars(metrics).items():
            pl_module.log(name, float(value), rank_zero_only=False, sync_dist=False)
        if trainer.is_global_zero:
            self._log_images(trainer, metrics, run_dir)

    def _log_images(self, trainer: L.Trainer, metrics: dict, run_dir: Path) -> None:
        from flona.io import read_image
        from flona.runs import log_images

        paths = run_dir / "plots" / "episodes.png"
        images = {"rollout/sr_grid": sr_heat_map(metrics),
                  **({"rollout/episodes": read_image(paths)} if paths.is_file() else {})}
        log_images(trainer.loggers, images, trainer.global_step)

def sr_heat_map(metrics: dict) -> np.ndarray:
    """(H, W, 3) uint8 image of SR (%) over tau_d (rows) x tau_c (columns), values written in the cells."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds, cs = list(metrics["sr"]), list(next(iter(metrics["sr"].values())))
    grid = np.array([[metrics["sr"][d][c] for c in cs] for d in ds])
    fig, ax = plt.subplots(figsize=(4.5, 2.4), dpi=100)
    ax.imshow(grid, vmin=0, vmax=100, cmap="viridis")
    ax.set_xticks(range(len(cs)), cs)
    ax.set_yticks(range(len(ds)), ds)
    ax.set_xlabel("tau_c (collisions)")
    ax.set_ylabel("tau_d [m]")
    for i in range(len(ds)):
        for j in range(len(cs)):
            ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", color="w" if grid[i, j] < 60 else "k")
    ax.set_title(f"SR % ({metrics['method']}, {metrics['episodes']} episodes)")
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    plt.close(fig)
    return image
