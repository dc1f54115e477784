"""``python -m terracld``: the same as the ``terracld`` command."""

from terracld.cli.main import main

main()
