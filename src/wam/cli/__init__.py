"""The ``wam`` command line.

Each subcommand lives in its own module here and declares ``COMMAND`` (a name, or a
``(group, name)`` pair such as ``("generate", "minslope")``), ``HELP`` and ``add_arguments(parser)``
and ``run(args) -> int``. :mod:`wam.cli.main` discovers them, so a command that is not built yet is
simply absent. Modules import heavy libraries (torch, newton, open3d) inside ``run`` only, which keeps
``wam --help`` fast; ``add_arguments`` runs only for the subcommand being called.

Flags come from the config dataclasses and the shared vocabulary of :mod:`wam.cli.options` (``--roi``
in metres, ``--device`` default auto, ``--seed``, ``--time-budget-s``, ``-q/--quiet``,
``--no-progress``); long jobs report through :func:`wam.progress.progress_bar`. A failure the user can
fix raises :class:`wam.errors.InputError` (one line, no traceback; see :mod:`wam.cli.main`).
"""
