"""``python -m flona.generate world=<preset> out_dir=<dir> seed=<n>``: build a FloNa-style dataset.

``shards=K shard=i`` builds the i-th of K slices of the world's scenes; a multirun over every shard builds the
whole world in K jobs (``python -m flona.generate -m shards=4 shard=0,1,2,3 hydra/launcher=cluster_cpu``), and
the world is complete when the last of them ends."""

from __future__ import annotations

from omegaconf import DictConfig

from flona.config import hydra_main
from flona.data.generation import generate_world


def generate(cfg: DictConfig) -> dict:
    summary = generate_world(cfg.out_dir, cfg.world, seed=cfg.seed, workers=cfg.workers,
                             overwrite=cfg.overwrite, show_progress=cfg.progress, shards=cfg.get("shards", 1),
                             shard=cfg.get("shard", 0))
    made = (f"{summary['scenes']} scenes, {summary['generated']} generated now, "
            f"{summary['images']} images in {summary['seconds']:.1f} s")
    if summary["shards"] == 1:
        print(f"world '{cfg.world.name}' ({made}) is at {summary['root']}")
    else:
        state = ("complete" if summary["complete"] else
                 f"{summary['complete_scenes']} of {summary['scenes']} scenes complete; the last shard to end "
                 "completes it")
        print(f"world '{cfg.world.name}', shard {summary['shard']} of {summary['shards']} "
              f"({summary['shard_scenes']} of its scenes; {made}) at {summary['root']}: {state}")
    return summary


@hydra_main("generate")
def main(cfg: DictConfig) -> None:
    generate(cfg)


if __name__ == "__main__":
    main()
