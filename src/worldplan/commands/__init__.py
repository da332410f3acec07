"""The ``worldplan`` subcommands, grouped by what they drive: each module holds its commands'
arguments, run and report, and a ``COMMANDS`` list; :mod:`worldplan.cli` builds the parser from them
and runs one. A command module may import anything of the package except :mod:`worldplan.cli`;
nothing but the CLI imports this package."""

from worldplan.commands import data, driving, experiments, model, records, training

COMMANDS = [*data.COMMANDS, *training.COMMANDS, *model.COMMANDS, *driving.COMMANDS, *records.COMMANDS,
            *experiments.COMMANDS]
