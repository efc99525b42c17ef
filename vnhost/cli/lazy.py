"""A click group whose commands live in modules imported only when a command is looked up.

Click's documented lazy-group pattern (``list_commands`` and ``get_command`` overridden; works on
click 7.1 through 8.x): ``vnhost calibrate`` imports the calibrate family's module and not the
others, and no command family imports numpy at import time, so ``vnhost CMD --help`` stays light.
``vnhost --help`` imports none of them: each command's first sentence is kept beside its module
(a test holds it equal to the command's own), and the help lists it whole.
"""

import importlib

import click


class LazyGroup(click.Group):
    """``lazy_commands``: command name -> (``"module:attribute"``, the module relative to this package;
    the command's short help, for the group's help); ``on_load``: called with each command once
    loaded (the group's options that every command also takes, ``-v`` and ``-q``)."""

    def __init__(self, *args, lazy_commands=None, on_load=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy_commands = dict(lazy_commands or {})
        self.on_load = on_load

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self.lazy_commands))

    def get_command(self, ctx, name):
        if name in self.lazy_commands and name not in self.commands:
            module, attribute = self.lazy_commands[name][0].split(":")
            command = getattr(importlib.import_module("." + module, __package__), attribute)
            if self.on_load is not None:
                self.on_load(command)
            self.add_command(command, name)
        return super().get_command(ctx, name)

    def format_commands(self, ctx, formatter):
        """Each command's first sentence whole, wrapped to the terminal (never cut mid-sentence)."""
        rows = []
        for name in self.list_commands(ctx):
            if name in self.lazy_commands and name not in self.commands:
                rows.append((name, self.lazy_commands[name][1]))
                continue
            command = self.get_command(ctx, name)
            if command is not None and not getattr(command, "hidden", False):
                rows.append((name, command.get_short_help_str(limit=1000)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)
