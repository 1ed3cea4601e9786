import sys

from gradientd.cli import main

sys.exit(main())
