"""The ``autodrive-p3`` command line. Subcommands call the same library functions as the DVC stages."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help=__doc__)


@app.callback()
def _main() -> None:
    """AutoDrive-P3 pipeline tools."""


@app.command()
def profile(path: Path, params: Path = Path("params.yaml")) -> None:
    """Print `-S key=value` arguments for `dvc exp run` that apply a params profile (validated first)."""
    from autodrive_p3.profiles import load_profile, overrides

    print(" ".join(f"-S {o}" for o in overrides(load_profile(path, params))))


build_app = typer.Typer(no_args_is_help=True, help="Build P3 samples from a dataset root.")
score_app = typer.Typer(no_args_is_help=True, help="Score predictions (nuScenes open loop, NAVSIM PDMS).")
app.add_typer(build_app, name="build")
app.add_typer(score_app, name="score")

# Commands are added to these groups (and to `app`) by the modules that own them, below.


@score_app.command("nuscenes")
def score_nuscenes(
    predictions: Path = typer.Option(..., help="JSONL or Parquet: sample_id + trajectory (6 x [x, y]) or completion"),
    samples: Path = typer.Option(..., help="P3 samples Parquet (data/p3/nuscenes/samples.parquet)"),
    occupancy: Path | None = typer.Option(None, help="occupancy.parquet (default: next to --samples)"),
    output: Path | None = typer.Option(None, "--output", "-o", help="write the metrics JSON here (else stdout)"),
) -> None:
    """nuScenes open-loop L2 and collision (ST-P3 and UniAD conventions) of a predictions file."""
    import json
    import os

    from autodrive_p3.metrics.nuscenes import score_nuscenes as score

    text = json.dumps(score(predictions, samples, occupancy), indent=2)
    if output is None:
        print(text)
        return
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.tmp-{os.getpid()}")
    tmp.write_text(text + "\n")
    os.replace(tmp, output)
    print(f"wrote {output}")


if __name__ == "__main__":
    app()
