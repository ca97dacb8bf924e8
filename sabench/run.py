"""``python -m sabench.run``: run one job, or a sweep with ``-m``.

Examples:
    python -m sabench.run                          # one job at the defaults
    python -m sabench.run -m radius=0,3,7 size=20,50

Every point of the sweep is validated before any job starts (:mod:`sabench.preflight`); a bad
value is one line on stderr and exit status 2. Each job writes its folder through
:func:`sabench.runner.run_job`; nothing else happens in here.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from sabench.config import register_configs, to_run_config
from sabench.errors import ConfigError, SabenchError
from sabench.preflight import flags_first, preflight
from sabench.runner import run_job

OmegaConf.register_new_resolver(
    "sabench_job_dir", lambda dirname: dirname or "default", replace=True
)
register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def _job(cfg: DictConfig) -> None:
    try:
        run_cfg = to_run_config(cfg)
        hc = HydraConfig.get()
        run_job(
            run_cfg,
            Path(hc.runtime.output_dir),
            resolved=OmegaConf.to_container(cfg, resolve=True),  # type: ignore[arg-type]
            overrides=list(hc.overrides.task),
        )
    except SabenchError as err:
        print(f"sabench: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def main() -> None:
    """Validate the whole command line, then hand it to Hydra."""
    sys.argv[1:] = flags_first(sys.argv[1:])
    try:
        preflight(sys.argv[1:])
    except ConfigError as err:
        print(f"sabench: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    _job()


if __name__ == "__main__":
    main()
