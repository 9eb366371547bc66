"""``python -m lct_ff.cli``: the same as the ``lct-ff`` console command."""
import sys

from lct_ff.cli import main

sys.exit(main())
