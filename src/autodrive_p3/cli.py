"""The ``autodrive-p3`` command line. Subcommands call the same library functions as the DVC stages.

It runs from any directory: ``--params`` names the params file, else ``params.yaml`` of the working directory or
the nearest folder above it is read, else the packaged defaults. Bad input (a missing or malformed file, a wrong
setting) prints one ``error: ...`` line naming the file and the field, exit status 1, never a traceback.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help=__doc__, pretty_exceptions_enable=False)
PARAMS_HELP = "params file (default: params.yaml here or above, else the packaged defaults)"


def _params(path: Path | None) -> Path:
    from autodrive_p3.config import find_params

    return path if path is not None else find_params()


def command():
    """The click command of :data:`app` with every help text escaped from Rich markup.

    Typer renders help through Rich, which reads ``[...]`` as a style tag and drops it: ``[[x, y, h] x 8]`` printed
    as ``[ x 8]``. Escaping here, once, covers every command a module adds to the app.
    """
    from rich.markup import escape
    from typer.core import TyperGroup

    root = typer.main.get_command(app)
    todo = [root]
    while todo:
        cmd = todo.pop()
        cmd.help = escape(cmd.help) if cmd.help else cmd.help
        for p in cmd.params:
            if getattr(p, "help", None):  # a plain click Argument has no help attribute
                p.help = escape(p.help)
        if isinstance(cmd, TyperGroup):
            todo.extend(cmd.commands.values())
    return root


def main(argv: list[str] | None = None) -> int:
    """The console entry point: :data:`app` with user errors (ValueError, OSError) as one line on stderr."""
    try:  # typer >= 0.20 carries its own copy of click: its exceptions are not the click package's
        from typer._click.exceptions import ClickException
    except ImportError:  # pragma: no cover - an older typer on the click package
        from click import ClickException

    try:
        rc = command().main(args=argv, standalone_mode=False)  # click returns a typer.Exit's code in this mode
    except typer.Exit as e:
        return e.exit_code
    except ClickException as e:  # usage errors: the usage line and the message, exit status 2
        e.show()
        return e.exit_code
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 1
    except (ValueError, OSError, KeyError) as e:  # ConfigError, DatasetError, ... name the file and the field
        typer.echo(f"error: {e}", err=True)
        return 1
    return rc if isinstance(rc, int) else 0


@app.callback()
def _main() -> None:
    """AutoDrive-P3 pipeline tools."""


@app.command()
def profile(path: Path, params: Path | None = typer.Option(None, help=PARAMS_HELP)) -> None:
    """Print `-S key=value` arguments for `dvc exp run` that apply a params profile (validated first)."""
    from autodrive_p3.profiles import load_profile, overrides

    print(" ".join(f"-S {o}" for o in overrides(load_profile(path, _params(params)))))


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


@score_app.command("navsim")
def score_navsim(
    cases: Path = typer.Option(..., help="metric cases: a JSONL file (p3-metric-case/1) or a folder of them"),
    trajectories: Path | None = typer.Option(
        None, help='trajectories JSONL: {"token": ..., "poses": [[x, y, h] x 8], ...} (or --predictions)'
    ),
    predictions: Path | None = typer.Option(
        None, help="the evaluate stage's predictions.parquet (or JSONL: sample_id + text or planning); needs --samples"
    ),
    samples: Path | None = typer.Option(None, help="P3 samples Parquet of --predictions (data/p3/navsim/...)"),
    version: str = typer.Option("v1", help="v1 (PDMS, navsim v1.1) or v2 (EPDMS, navsim main)"),
    human_filter: bool = typer.Option(False, "--human-filter", help="v2 human penalty filter"),
    extended_comfort: bool = typer.Option(False, "--extended-comfort", help="v2 EC between consecutive frames"),
    workers: int = typer.Option(1, help="parallel worker processes"),
    out: Path | None = typer.Option(None, help="write the JSON lines here (atomically) instead of stdout"),
) -> None:
    """NAVSIM PDM score of every trajectory: one JSON line per trajectory; the dataset means go to stderr."""
    import json
    import sys

    from autodrive_p3.atomic import write_text
    from autodrive_p3.evaluation.predictions import navsim_trajectories
    from autodrive_p3.metrics.pdms import aggregate
    from autodrive_p3.metrics.pdms_batch import read_trajectories, score_trajectories, to_json_line

    if version not in ("v1", "v2"):
        raise typer.BadParameter(f"--version must be v1 or v2, got {version!r}")
    if (trajectories is None) == (predictions is None) or (predictions is not None and samples is None):
        raise typer.BadParameter("give --trajectories, or --predictions with --samples")
    if trajectories is not None:
        records, source = read_trajectories(trajectories), trajectories
    else:
        records, source = navsim_trajectories(predictions, samples), predictions
    args = (version, human_filter, workers, extended_comfort)
    rows = score_trajectories(cases, records, *args, trajectories_path=source)  # type: ignore[arg-type]
    text = "".join(to_json_line(r) + "\n" for r in rows)
    if out is None:
        sys.stdout.write(text)
    else:
        write_text(out, text)
    numeric = [{k: v for k, v in r.items() if isinstance(v, float)} for r in rows]
    print(json.dumps(aggregate(numeric)), file=sys.stderr)


@score_app.command("nuscenes")
def score_nuscenes(
    predictions: Path = typer.Option(
        ..., help="the evaluate stage's predictions.parquet, or JSONL / Parquet: sample_id + text or planning"
    ),
    samples: Path = typer.Option(..., help="P3 samples Parquet (data/p3/nuscenes/samples.parquet)"),
    occupancy: Path | None = typer.Option(None, help="occupancy.parquet (default: next to --samples)"),
    out: Path | None = typer.Option(None, help="write the metrics JSON here (atomically) instead of stdout"),
) -> None:
    """nuScenes open-loop L2 and collision (ST-P3 and UniAD), by the evaluate stage's rules, of a predictions file."""
    import json

    from autodrive_p3.atomic import write_text
    from autodrive_p3.evaluation.predictions import score_nuscenes as score

    text = json.dumps(score(predictions, samples, occupancy), indent=2)
    if out is None:
        print(text)
        return
    write_text(out, text + "\n")
    print(f"wrote {out}")


@app.command()
def evaluate(
    model: str = typer.Argument(
        ...,
        help="a model folder, a name under models_dir (sft, grpo/p3), a baseline (constant_velocity, ego_mlp, "
        "gt), or a registry reference models:/<name>@<alias>",
    ),
    benchmark: str = typer.Option(..., help="nuscenes or navsim"),
    samples: Path = typer.Option(..., help="P3 samples Parquet (data/p3/<benchmark>/samples.parquet)"),
    out: Path = typer.Option(..., help="folder for metrics.json and predictions.parquet"),
    occupancy: Path | None = typer.Option(
        None, help="nuScenes collision GT (default: occupancy.parquet next to --samples)"
    ),
    cases: Path | None = typer.Option(
        None, help="NAVSIM metric cases folder (default: <data_dir>/<evaluate.navsim_cases>)"
    ),
    mode: str | None = typer.Option(
        None,
        help="thinking mode: fast, detailed or adaptive (default: the model's trained mode, else evaluate.modes[0])",
    ),
    backend: str | None = typer.Option(
        None, help="hf (in process) or openai (a vLLM server; default: evaluate.generation)"
    ),
    split: str = typer.Option("test", help="which split of --samples answers (ego_mlp is fitted on its train split)"),
    max_samples: int = typer.Option(0, help="the first N samples of the split (0: all)"),
    max_new_tokens: int | None = typer.Option(
        None, help="generation budget (default: evaluate.generation; 0: derived from the train answers of --samples)"
    ),
    root: Path | None = typer.Option(
        None, help="where sample frame paths are relative to (default: the project root)"
    ),
    params: Path | None = typer.Option(None, help=PARAMS_HELP),
) -> None:
    """Answer and score one benchmark's samples with one model, by the evaluate stage's own scoring functions."""
    import dataclasses
    import json

    from autodrive_p3.config import load_params
    from autodrive_p3.evaluation.run import evaluate_model
    from autodrive_p3.tracking import project_root

    if backend not in (None, "hf", "openai"):
        raise typer.BadParameter(f"--backend must be hf or openai, got {backend!r}")
    if mode not in (None, "fast", "detailed", "adaptive"):
        raise typer.BadParameter(f"--mode must be fast, detailed or adaptive, got {mode!r}")
    p = load_params(_params(params))
    generation = p.evaluate.generation
    if backend is not None:
        generation = dataclasses.replace(generation, backend=backend)
    if max_new_tokens is not None:
        generation = dataclasses.replace(generation, max_new_tokens=max_new_tokens)
    # stdout carries the metrics JSON only (`... | jq`): what libraries print meanwhile (DeepSpeed's accelerator
    # warning, imported by transformers when installed) goes to stderr
    args = (model, benchmark, samples, out, p, occupancy, cases, split, max_samples, generation)
    with contextlib.redirect_stdout(sys.stderr):
        metrics = evaluate_model(*args, root or project_root(), mode=mode)
    print(json.dumps(metrics, indent=2, sort_keys=True))
    print(f"wrote {out / 'metrics.json'} and {out / 'predictions.parquet'}", file=sys.stderr)


@app.command()
def gallery(
    predictions: Path = typer.Option(
        ...,
        help="a predictions file: the evaluate stage's or `evaluate`'s predictions Parquet, or JSONL / Parquet "
        "with sample_id + text or planning",
    ),
    out: Path = typer.Option(..., help="folder for index.html and the copied frames"),
    samples: list[Path] = typer.Option(
        None,
        help="samples Parquet of the records (repeatable; default: <data_dir>/p3/{nuscenes,navsim}/samples.parquet)",
    ),
    root: Path | None = typer.Option(
        None, help="where sample frame paths are relative to (default: the project root)"
    ),
    params: Path | None = typer.Option(None, help="data_dir from here; " + PARAMS_HELP),
) -> None:
    """A static HTML page of a model's answers: one card per sample, sortable by error, filterable by command and
    failure reason (no network: frames copied beside it, script inline)."""
    from autodrive_p3.config import load_params
    from autodrive_p3.evaluation.gallery import build_gallery
    from autodrive_p3.tracking import project_root

    data_dir = Path(load_params(_params(params)).common.data_dir)
    files = samples or [data_dir / "p3" / s / "samples.parquet" for s in ("nuscenes", "navsim")]
    print(build_gallery(predictions, files, out, root or project_root()))


def _bar(desc: str, unit: str):
    """A progress bar driven by the builders' ``progress(n, total)`` callback (quiet under CI / without a TTY)."""
    from autodrive_p3.progress import counter

    return counter(desc, unit)


def _fail(e: Exception) -> typer.Exit:
    """Bad input: the message (it names the file and the field) instead of a traceback; exit status 1."""
    typer.echo(f"error: {e}", err=True)
    return typer.Exit(1)


def _rules(params: Path | None):
    from autodrive_p3.config import load_params

    return load_params(_params(params)).build_data


@build_app.command("nuscenes")
def build_nuscenes_cmd(
    dataroot: Path = typer.Option(..., help="nuScenes dataroot (holds <version>/, samples/, maps/, can_bus/)"),
    version: str = typer.Option(..., help="version folder, e.g. v1.0-mini"),
    split: str = typer.Option(..., help="devkit split (train, val, mini_train, mini_val, ...) or 'all'"),
    out: Path = typer.Option(..., help="samples Parquet file to write"),
    label: str = typer.Option("", help="P3 split column (default: test for val, mini_val and test, else train)"),
    occupancy: Path = typer.Option(None, help="collision GT file (default: <out folder>/occupancy.parquet)"),
    frames: Path = typer.Option(None, help="frame folder (default: <out folder>/frames)"),
    params: Path | None = typer.Option(None, help="labelling rules from its build_data section; " + PARAMS_HELP),
    workers: int = typer.Option(0, help="parallel processes (default: build_data.workers)"),
) -> None:
    """Build P3 samples + collision GT from a nuScenes-format dataroot (through the official devkit)."""
    from autodrive_p3.data.build import nuscenes_to_files, rules_from
    from autodrive_p3.data.nuscenes import default_label

    cfg = _rules(params)
    bar, update = _bar(f"nuscenes {split}", "key frame")
    try:
        with bar:
            build = nuscenes_to_files(
                dataroot,
                version,
                {label or default_label(split): split},
                out,
                occupancy or out.parent / "occupancy.parquet",
                frames or out.parent / "frames",
                rules_from(cfg),
                update,
                workers or cfg.workers,
            )
    except ValueError as e:  # DatasetError, ImageError and bad split names are ValueErrors
        raise _fail(e) from None
    print(f"{len(build.samples)} samples -> {out}")


@build_app.command("navsim")
def build_navsim_cmd(
    root: Path = typer.Option(..., help="NAVSIM root (holds navsim_logs/, sensor_blobs/, optional metric_cases/)"),
    split: str = typer.Option(..., help="navsim_logs folder, e.g. test, trainval, mini"),
    out: Path = typer.Option(..., help="samples Parquet file to write"),
    label: str = typer.Option(
        "", help="P3 split column (default: test if the folder name contains 'test', else train)"
    ),
    frames: Path = typer.Option(None, help="frame folder (default: <out folder>/frames)"),
    params: Path | None = typer.Option(None, help="labelling rules from its build_data section; " + PARAMS_HELP),
) -> None:
    """Build P3 samples from NAVSIM logs + sensor blobs (log pickles read with a restricted unpickler)."""
    from autodrive_p3.data.build import navsim_to_files, rules_from
    from autodrive_p3.data.navsim import default_label

    cfg = _rules(params)
    label = label or default_label(split)
    bar, update = _bar(f"navsim {split}", "log")
    try:
        with bar:
            build = navsim_to_files(
                root,
                {label: split},
                out,
                frames or out.parent / "frames",
                rules_from(cfg),
                cfg.navsim_frame_interval,
                cfg.large_vehicle_length_m,
                update,
            )
    except ValueError as e:  # DatasetError, UnsafePickleError and ImageError are ValueErrors
        raise _fail(e) from None
    print(f"{len(build.samples)} samples -> {out}")


@app.command()
def show(
    sample_id: str,
    out: Path = typer.Option(None, help="PNG to write (default: reports/show/<SAMPLE_ID>.png)"),
    world: Path = typer.Option(
        None,
        help="dataset roots <world>/{nuscenes,navsim} for the calibration "
        "(default: <data_dir>/world; 'none' skips the trajectory projection)",
    ),  # fmt: skip
    predictions: Path | None = typer.Option(
        None,
        help="a predictions file (the evaluate stage's, or JSONL: sample_id + text or planning): the model's "
        "boxes, actions and plan beside the ground truth",
    ),
    params: Path | None = typer.Option(None, help="data_dir and nuScenes version from here; " + PARAMS_HELP),
) -> None:
    """A PNG of one sample: frames, key-object boxes and labels, GT trajectory on the front image, and a BEV."""
    from autodrive_p3.config import load_params
    from autodrive_p3.data.show import show as show_sample

    p = load_params(_params(params))
    data_dir = Path(p.common.data_dir)
    roots = None if str(world) == "none" else (world or data_dir / "world")
    record = None
    if predictions is not None:
        from autodrive_p3.evaluation.predictions import read_predictions

        record = next((r for r in read_predictions(predictions) if r["sample_id"] == sample_id), None)
        if record is None:
            raise KeyError(f"{predictions}: no prediction for sample {sample_id!r}")
    print(show_sample(sample_id, data_dir, roots, p.build_data.nuscenes_version, out, record))


registry_app = typer.Typer(no_args_is_help=True, help="The MLflow model registry: versions, aliases, promotion.")
app.add_typer(registry_app, name="registry")


def _registry(params: Path | None):
    from autodrive_p3.config import load_params
    from autodrive_p3.registry import connect

    p = load_params(_params(params))
    return p, connect(p.tracking.uri)


@registry_app.command("list")
def registry_list(
    prefix: str = typer.Option("", help="only registered models whose name starts with this"),
    params: Path | None = typer.Option(None, help="tracking.uri from here; " + PARAMS_HELP),
) -> None:
    """Every registered model: its versions (model folder, gate outcome) and aliases."""
    from autodrive_p3.registry import list_models

    _, client = _registry(params)
    models = list_models(client, prefix)
    if not models:
        print("no registered models" + (f" starting with {prefix!r}" if prefix else ""))
    for m in models:
        print(f"{m['name']}  aliases: " + (", ".join(f"@{a}={v}" for a, v in sorted(m["aliases"].items())) or "none"))
        for v in m["versions"]:
            marks = " ".join(f"@{a}" for a in v["aliases"])
            gate = v["tags"].get("p3.gate", "-")
            print(f"  v{v['version']:<4} {v['model'] or '?':<20} gate: {gate:<7} {marks}")


@registry_app.command("show")
def registry_show(
    name: str,
    version: str = typer.Argument(None, help="a version number or @alias (default: the whole registered model)"),
    params: Path | None = typer.Option(None, help="tracking.uri from here; " + PARAMS_HELP),
) -> None:
    """A registered model (aliases, versions) or one version (source, run, tags) as JSON."""
    import json

    from autodrive_p3.registry import describe, get_version

    _, client = _registry(params)
    if version is None:
        print(json.dumps(describe(client, name), indent=2))
        return
    mv = get_version(client, name, version)
    shown = {"name": name, "version": str(mv.version), "aliases": sorted(mv.aliases), "source": mv.source}
    print(json.dumps({**shown, "run_id": mv.run_id, "tags": dict(mv.tags)}, indent=2, sort_keys=True))


@registry_app.command("promote")
def registry_promote(
    name: str,
    version: str = typer.Argument(..., help="the version number (or @alias, e.g. @challenger) to promote"),
    force: bool = typer.Option(False, "--force", help="skip the promotion gates"),
    params: Path | None = typer.Option(None, help="register policy and tracking.uri from here; " + PARAMS_HELP),
) -> None:
    """Make a version the @champion (the old one becomes @previous), behind the register gates unless --force."""
    import json

    from autodrive_p3.evaluation.promotion import promote

    p, client = _registry(params)
    result = promote(client, name, version, p.register, p.common.seed, force)
    print(json.dumps(result, indent=2, sort_keys=True))
    if not result["promoted"]:
        raise ValueError(f"{name}: version {version} failed the promotion gates (see above; --force skips them)")


@registry_app.command("rollback")
def registry_rollback(
    name: str, params: Path | None = typer.Option(None, help="tracking.uri from here; " + PARAMS_HELP)
) -> None:
    """Move @champion back to @previous."""
    from autodrive_p3.registry import rollback

    _, client = _registry(params)
    moved = rollback(client, name)
    print(f"{name}: @champion {moved['from']} -> {moved['to']}")


if __name__ == "__main__":
    sys.exit(main())


@app.command()
def drive(
    models: list[str] = typer.Argument(
        ...,
        help="policies that drive: expert, constant_velocity, ego_mlp, a model folder or a name under models_dir "
        "(sft, grpo/p3), or a registry reference models:/<name>@<alias>",
    ),
    out: Path = typer.Option(..., help="folder for metrics.json, episodes.json, closed_loop.md and gifs/"),
    episodes: int | None = typer.Option(None, help="held-out episodes (default: closed_loop.episodes)"),
    samples: Path | None = typer.Option(
        None, help="NAVSIM samples Parquet: ego_mlp's fit, a model's budget (default: <data_dir>/p3/navsim/...)"
    ),
    root: Path | None = typer.Option(None, help="where frame paths are relative to (default: the project root)"),
    params: Path | None = typer.Option(None, help=PARAMS_HELP),
) -> None:
    """Closed loop: each policy drives the held-out episodes of the reactive synthetic world (the closed_loop
    stage's own function, docs/closed-loop.md); prints the per-policy metrics as JSON."""
    import dataclasses
    import json

    from autodrive_p3.config import load_params
    from autodrive_p3.evaluation.closed_loop_run import run_closed_loop
    from autodrive_p3.tracking import project_root

    path = _params(params)
    p = load_params(path)
    if episodes is not None:
        try:
            p = dataclasses.replace(p, closed_loop=dataclasses.replace(p.closed_loop, episodes=episodes))
        except ValueError as e:
            raise typer.BadParameter(f"--episodes: {e}") from None
    files = samples or Path(p.common.data_dir) / "p3" / "navsim" / "samples.parquet"
    with contextlib.redirect_stdout(sys.stderr):
        metrics = run_closed_loop(p, out, files, root or project_root(), tuple(models), params_file=path)
    print(json.dumps(metrics, indent=2, sort_keys=True))
    print(f"wrote {out / 'metrics.json'}, {out / 'closed_loop.md'} and {out / 'gifs'}", file=sys.stderr)
