"""Script form of `catwarp bench throughput` (same options): python bench/throughput.py --nworld 1024 4096."""

import sys

from catwarp.cli import main

if __name__ == "__main__":
  sys.exit(main(["bench", "throughput", *sys.argv[1:]]))
