"""The ``llm-nar`` subcommands, one module per subcommand or family; ``cli.py`` assembles them.

Each module exports ``add_<command>(sub)`` (its argparse part, with ``func`` set to what runs it).
``options`` holds the option groups several commands share and ``planner_from_args``; ``argtypes`` the
argparse ``type=`` functions. The top layer: no module outside this package and ``cli.py`` imports from here
(test/test_layers.py).
"""
