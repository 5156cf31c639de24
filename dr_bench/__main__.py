import sys

from dr_bench.cli import main

sys.exit(main())
