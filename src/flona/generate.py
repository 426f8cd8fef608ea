"""``python -m flona.generate world=<preset> out_dir=<dir> seed=<n>``: build a FloNa-style dataset."""

from __future__ import annotations

from omegaconf import DictConfig

from flona.config import hydra_main
from flona.data.generation import generate_world


def generate(cfg: DictConfig) -> dict:
    summary = generate_world(cfg.out_dir, cfg.world, seed=cfg.seed, workers=cfg.workers,
                             overwrite=cfg.overwrite, show_progress=cfg.progress)
    print(f"world '{cfg.world.name}' ({summary['scenes']} scenes, {summary['generated']} generated now, "
          f"{summary['images']} images in {summary['seconds']:.1f} s) is at {summary['root']}")
    return summary


@hydra_main("generate")
def main(cfg: DictConfig) -> None:
    generate(cfg)


if __name__ == "__main__":
    main()
