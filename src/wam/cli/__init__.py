"""The ``wam`` command line.

Each subcommand lives in its own module here and declares ``COMMAND`` (a name, or a
``(group, name)`` pair such as ``("generate", "minslope")``), ``HELP`` and ``add_arguments(parser)``
and ``run(args) -> int``. :mod:`wam.cli.main` discovers them, so a command that is not built yet is
simply absent. Modules import heavy libraries (torch, newton, open3d) inside ``run`` only, which keeps
``wam --help`` fast.
"""
