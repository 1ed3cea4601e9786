import sys

from gradientd.commands.cli import main

sys.exit(main())
