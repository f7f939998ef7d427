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

world_app = typer.Typer(no_args_is_help=True, help="Look at the synthetic world (frames with projected boxes).")
app.add_typer(world_app, name="world")


@world_app.command("show")
def world_show(
    root: Path = Path("data/world/nuscenes"),
    version: str = "v1.0-p3synth",
    scene: str | None = None,
    index: int = 8,
    out: Path = Path("world_frame.png"),
    scale: int = 2,
) -> None:
    """Draw a nuScenes CAM_FRONT key frame with its annotation boxes (read back through the devkit)."""
    from autodrive_p3.world.viz import show_nuscenes

    print(show_nuscenes(root, version, scene, index, out, scale))


@world_app.command("show-navsim")
def world_show_navsim(
    log: str,
    root: Path = Path("data/world/navsim"),
    split: str = "test",
    frame: int = 5,
    out: Path = Path("world_navsim_frame.png"),
    scale: int = 1,
) -> None:
    """Draw a NAVSIM log frame (CAM_L0 | CAM_F0 | CAM_R0) with its annotation boxes."""
    from autodrive_p3.world.viz import show_navsim

    print(show_navsim(root, split, log, frame, out, scale))


if __name__ == "__main__":
    app()
