"""The ``logogeo`` command line (a typer app).

Each subcommand lives in its own module of :mod:`eval` and imports its heavy dependencies
(mujoco, open3d, torch, ...) inside the command, so ``logogeo --help`` stays fast.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="logogeo",
    help="Localization drift and planning for a ground robot with an RGB-D camera.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


train_app = typer.Typer(help="Train the learned models (implicit localizer, planners).",
                        no_args_is_help=True)
app.add_typer(train_app, name="train")


def _register() -> None:
    from eval import (
        ablate,
        catalog,
        dagger,
        drift,
        generate,
        navigate,
        scaling,
        selection,
        train,
        traj_cli,
        walkthrough,
    )

    app.add_typer(ablate.ablate_app, name="ablate")

    app.command("walkthrough", help=walkthrough.walkthrough.__doc__)(walkthrough.walkthrough)
    app.command("demo", help=walkthrough.demo.__doc__)(walkthrough.demo)
    app.command("drift", help=drift.drift_command.__doc__)(drift.drift_command)
    app.command("generate", help=generate.generate.__doc__)(generate.generate)
    app.command("navigate", help=navigate.navigate_command.__doc__)(navigate.navigate_command)
    app.command("localizers", help=catalog.localizers_command.__doc__)(catalog.localizers_command)
    app.command("planners", help=catalog.planners_command.__doc__)(catalog.planners_command)
    app.command("ape", help=traj_cli.ape.__doc__)(traj_cli.ape)
    app.command("rpe", help=traj_cli.rpe.__doc__)(traj_cli.rpe)
    train_app.command("localizer", help=train.train_localizer.__doc__)(train.train_localizer)
    train_app.command("planner", help=train.train_planner.__doc__)(train.train_planner)
    train_app.command("reconstruction", help=train.reconstruction.__doc__)(train.reconstruction)
    train_app.command("mounts", help=train.mounts.__doc__)(train.mounts)
    train_app.command("validate", help=train.validate.__doc__)(train.validate)
    train_app.command("dagger", help=dagger.command.__doc__)(dagger.command)
    train_app.command("select", help=selection.command.__doc__)(selection.command)
    train_app.command("scaling", help=scaling.scaling_command.__doc__)(scaling.scaling_command)


_register()


def _base(name: str) -> type[BaseException]:
    """click's ``ClickException`` / ``UsageError`` (typer may vendor click: found through BadParameter)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == name)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``logogeo`` console script.

    A usage error (a bad option value, a missing or unreadable input, a malformed config: exit code
    2) is printed as one line, ``Error: <what and how to fix it> (see 'logogeo <command> --help')``,
    without a traceback and without the usage box.
    """
    import sys

    click_error, usage_error = _base("ClickException"), _base("UsageError")
    try:
        code = app(args=argv, prog_name="logogeo", standalone_mode=False)
    except typer.Abort:
        typer.echo("Aborted!", err=True)
        sys.exit(1)
    except click_error as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `logogeo`: the help
            exc.show()  # type: ignore[attr-defined]
            sys.exit(2)
        where = getattr(getattr(exc, "ctx", None), "command_path", None)
        hint = f" (see '{where} --help')" if where and isinstance(exc, usage_error) else ""
        message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]  # one line
        typer.echo(f"Error: {message}{hint}", err=True)
        sys.exit(getattr(exc, "exit_code", 1))
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
