"""``cbm config``: inspect the configuration."""

from __future__ import annotations

import typer

from analysis._options import ConfigOpt, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    group = typer.Typer(help="Show or check configuration files.", no_args_is_help=True)

    @group.command("show")
    def show(config: str = ConfigOpt) -> None:
        """Print the embedded default configuration as TOML (or a checked copy of --config).

        A checked copy has every section with defaults filled in: [model], [costs], the simulator's
        [bearing] and [operation], and [transfer]/[background] when the file has them. An unknown
        key in a simulator section is an error (exit code 2).
        """
        with handle_errors():
            from analysis.config import default_config_toml

            if config is None:
                typer.echo(default_config_toml(), nl=False)
            else:
                from analysis.config import dumps
                from cbm_pomdp.model import CBMProblem
                from simulator.config import config_sections

                problem = CBMProblem.from_toml(config)
                typer.echo(dumps({**problem.to_dict(), **config_sections(config)}), nl=False)

    app.add_typer(group, name="config")
