"""The ``asgard`` command line."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help="ASGARD: action-space guard for quadrotor RL.")


@app.callback()
def _root() -> None:
    """ASGARD: train, evaluate and reproduce defences against action-space attacks on quadrotors."""


@app.command()
def demo(
    out: Path = typer.Option(Path("results/demo"), help="Folder for the summary JSON and the PNG plots."),
    drones: int = typer.Option(16, min=1, help="Drones flying velocity commands."),
    seconds: float = typer.Option(12.0, min=1.0, help="Flight time of the velocity-command demo, s."),
) -> None:
    """Fly a batch of drones on velocity commands, and the scripted controller on a mission with and
    without the Table 1 pitch attack; print a summary and write PNG plots."""
    from asgard.demo import run_demo

    run_demo(out, drones=drones, seconds=seconds)


def main() -> None:
    """Entry point."""
    app()


if __name__ == "__main__":
    main()
