"""`python -m dos_envs.benchmark`, the same as the `dos-bench` command."""
import sys

from dos_envs.benchmark.runner import main

sys.exit(main())
