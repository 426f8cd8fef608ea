"""``python -m flona.study study=<smoke|quick|paper> [study.<key>=...]``."""

from omegaconf import DictConfig

from flona.config import hydra_main
from flona.study import run_study


@hydra_main("study")
def main(cfg: DictConfig) -> None:
    run_study(cfg)


if __name__ == "__main__":
    main()
