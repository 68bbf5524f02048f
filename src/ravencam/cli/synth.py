"""``ravencam synth OUT --pairs N --seed S``: write a synthetic stereo dataset (and/or a preview)."""

from __future__ import annotations

from pathlib import Path

import typer

from ravencam.cli.app import app, fail

__all__ = ["synth_command"]


@app.command("synth")
def synth_command(
    out: Path | None = typer.Argument(
        None, help="Dataset folder to write (or resume): left/, right/, coco.json, via.json, truth.jsonl."
    ),
    pairs: int = typer.Option(100, "--pairs", "-n", help="Number of stereo pairs."),
    seed: int = typer.Option(
        0, "--seed", help="Dataset seed: pair i is drawn from the seed sequence (SEED, i)."
    ),
    config: Path | None = typer.Option(
        None, "--config", "-c", help="Scene config TOML (SceneConfig keys, see docs/scenes.md)."
    ),
    preview: Path | None = typer.Option(
        None, "--preview", help="Also draw the first pairs with their truth into this PNG."
    ),
    preview_pairs: int = typer.Option(3, "--preview-pairs", help="Pairs in the preview."),
    poses: list[Path] | None = typer.Option(
        None,
        "--poses",
        help="Run log(s) (run.jsonl of demo or drive --record): compose each pair's fresh scene for a "
        "camera pose recorded there (on-policy scenes).",
    ),
    run_scenario: str = typer.Option(
        "transfer",
        "--run-scenario",
        help="The simulated run that wrote --poses (demo --scenario), whose world maps its arm-frame poses "
        "into the scene's frame; 'none': the poses are in the scene's frame already.",
    ),
    run_seed: int = typer.Option(0, "--run-seed", help="That run's scene seed (demo --seed)."),
    run_displaced: bool = typer.Option(
        True, "--run-displaced/--run-composed", help="That run's start (demo --displaced/--composed)."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
) -> None:
    """Render random dry-lab peg-transfer scenes with exact ground truth (deterministic for a seed)."""
    if out is None and preview is None:
        fail("give an output folder OUT, --preview OUT.png, or both")
    if pairs <= 0:
        fail(f"--pairs must be ≥ 1, got {pairs}")
    if preview is not None and preview_pairs <= 0:
        fail(f"--preview-pairs must be ≥ 1, got {preview_pairs}")

    from ravencam.outputs import output_dir, output_path
    from ravencam.scene.config import SceneConfig, load_scene_config

    if out is not None:
        output_dir(out, what="dataset folder")  # a name too long or a file in its place: one sentence
    if preview is not None:
        output_path(preview, what="preview", overwrite=True, parents=True)
    cfg = load_scene_config(config) if config is not None else SceneConfig()
    recorded = None
    if poses:
        if out is None:
            fail("--poses needs an output folder OUT")
        from ravencam.sources.world import run_poses

        scenario = None if run_scenario == "none" else run_scenario
        recorded = [
            p
            for log in poses
            for p in run_poses(log, scenario=scenario, seed=run_seed, displaced=run_displaced)
        ]
    if out is not None:
        _write(out, pairs, seed, cfg, progress, recorded)
    if preview is not None:
        _preview(preview, cfg, seed, min(preview_pairs, pairs))


def _write(out: Path, pairs: int, seed: int, cfg, show_progress: bool, poses=None) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ravencam.scene.dataset import write_dataset

    columns = (TextColumn("synth"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not show_progress, transient=True) as bar:
        task = bar.add_task("pairs", total=pairs)
        write_dataset(
            out, pairs, seed, cfg, progress=lambda done, total: bar.update(task, completed=done), poses=poses
        )
    typer.echo(f"wrote {pairs} pairs to {out}" + (f" from {len(poses)} recorded poses" if poses else ""))


def _preview(path: Path, cfg, seed: int, pairs: int) -> None:
    import cv2

    from ravencam.errors import SceneError
    from ravencam.scene.preview import preview_sheet

    sheet = preview_sheet(cfg, seed, pairs)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        ok = cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    except (OSError, cv2.error) as err:
        raise SceneError(f"cannot write preview {path}: {err}") from err
    if not ok:
        raise SceneError(
            f"cannot write preview {path}: OpenCV refused the path (is it writable, ending in .png?)"
        )
    typer.echo(f"wrote preview of {pairs} pairs to {path}")
