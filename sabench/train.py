"""``python -m sabench.train (controller=dqn | estimator=NAME) [overrides] [-m] [--out DIR]``.

Trains the model a config asks for and saves it under the key of that config (see
:mod:`sabench.models`), so a later ``python -m sabench.run`` with the same config finds it.
``estimator=NAME`` (any estimator but ``none``) also makes the estimator's calibration of
prediction regions (:mod:`sabench.conformal.calibration`) in the same folder, after its model
if it has one.
``-m`` trains one model per sweep point. The config is the run's own (``conf/config.yaml``);
every point is validated before any training starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from sabench import models
from sabench.config import RunConfig, flow_settings, register_configs, to_run_config
from sabench.errors import ConfigError, ModelError
from sabench.preflight import CONF_DIR, expand, preflight
from sabench.text import plain


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m sabench.train",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-m", "--multirun", action="store_true", help="one model per sweep point")
    parser.add_argument("--out", type=Path, default=models.TRAINED_MODELS, help="model folder")
    parser.add_argument("--force", action="store_true", help="retrain even if the model exists")
    parser.add_argument("overrides", nargs="*", help="config overrides, as for sabench.run")
    # Intermixed: `controller=dqn -m radius=0,1` puts a flag between overrides.
    args = parser.parse_intermixed_args(argv)
    head = ["-m"] if args.multirun else []
    try:
        preflight([*head, *args.overrides])
        points = expand(args.overrides, args.multirun)
        register_configs()
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfgs = [to_run_config(compose("config", overrides=p)) for p in points]
        # Here, once every point is valid: the runner imports pandas (and this, torch).
        from sabench.runner.job import set_torch_threads

        for point, cfg in zip(points, cfgs, strict=True):
            started = time.time()
            # Fixed threads: float sums in torch depend on them, and training must repeat exactly.
            set_torch_threads(cfg.torch_threads)
            paths = []
            trains_controller = hasattr(cfg.controller, "train_model")
            if hasattr(cfg.estimator, "train_model"):
                # With a trainable controller the estimator is what its flow runs on: trained
                # if missing, but --force retrains only the controller.
                force = args.force and not trains_controller
                paths.append(cfg.estimator.train_model(args.out, force=force))
            if trains_controller:
                paths.append(
                    cfg.controller.train_model(
                        cfg.radius, args.out, force=args.force, flow=flow_settings(cfg)
                    )
                )
            if cfg.estimator.name != "none" and not trains_controller:
                # The estimator's calibrated regions, beside its model (made after it).
                paths.append(_calibrate(cfg, args.out, force=args.force))
            if not paths:
                raise ConfigError(
                    f"controller={cfg.controller.name} and estimator={cfg.estimator.name} have "
                    "nothing to train; choose controller=dqn or an estimator"
                )
            for path in paths:
                print(f"{','.join(point) or 'defaults'}: {describe(Path(path), started)}")
    except (ConfigError, ModelError) as err:
        print(f"sabench.train: error: {err}", file=sys.stderr)
        return 2
    return 0


def describe(path: Path, started: float) -> str:
    """``trained|kept <kind> <path> (<final figure>)``: what the command did with one file."""
    sidecar = path.with_suffix(".json")
    try:
        data = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return str(path)
    verb = "trained" if sidecar.stat().st_mtime >= started - 1e-3 else "kept"
    kind = data.get("kind", "model")
    training = data.get("training") or {}
    if "best_val_loss" in training:
        curve = training.get("curve") or [{}]
        best = next((c for c in curve if c.get("epoch") == training.get("best_epoch")), curve[-1])
        acc = best.get("val_accuracy")
        figure = (
            f"validation loss {training['best_val_loss']:.4f} at epoch {training['best_epoch']}"
        )
        figure += f", accuracy {acc:.3f}" if acc is not None else ""
    elif training.get("eval_curve"):
        last = training["eval_curve"][-1]
        figure = f"evaluation reward {last['mean_reward']:.2f} after {last['timesteps']} steps"
    elif kind == "calib":
        spec = data.get("spec") or {}
        figure = f"{spec.get('episodes', '?')} calibration trajectories, made {data.get('made')}"
    else:
        figure = ""
    return f"{verb} {kind} {path}" + (f" ({figure})" if figure else "")


def _calibrate(cfg: RunConfig, out: Path, force: bool) -> Path:
    """Make (or check) the estimator's calibration in ``out``; return its path."""
    from sabench.conformal import calibration as cal

    hs = cfg.horizon_study
    length = hs.length or 4 * cfg.size
    spec = cal.calibration_spec(
        cfg.estimator, cfg.conformal, cfg.size, length, hs.min_history, gaps=cal.run_gaps(cfg)
    )
    path = Path(out) / f"{cal.calibration_key(spec)}.npz"
    if path.exists() and not force:
        cal.load(path, spec)  # refuses a corrupted or mismatched file
        return path
    estimator = cfg.estimator
    if hasattr(estimator, "model_dir"):  # the model just trained into out, not another
        estimator = dataclasses.replace(estimator, model_dir=str(out))
    made = cal.calibrate(estimator.build(), spec)
    return cal.save(made, Path(out))


if __name__ == "__main__":
    sys.exit(main())
