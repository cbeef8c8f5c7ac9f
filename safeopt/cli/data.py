"""``safeopt data``: get, locate and verify the NGSIM US-101 merge data.

- ``safeopt data fetch [--dest DIR] [--force]``: download the processed files from their public origin
  (the thesis's repository, edales3/safe-BC) into the user cache (or DIR) and verify their sha256; a
  file that fails its checksum is deleted, never used.
- ``safeopt data where [--data DIR]``: print the folder the toolkit would read, and why: the same lookup as
  ``safeopt merge`` (DIR, else SAFEOPT_DATA, else the user cache, else ../shared/ngsim/us101-merges beside
  the checkout or the working folder).
- ``safeopt data verify [--data DIR]``: check the files' sha256 sums.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safeopt.cli.text import plain


def register(sub) -> None:
    p = sub.add_parser("data", help="fetch, locate or verify the NGSIM US-101 merge data", description=plain(__doc__),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=("fetch", "where", "verify"), help="what to do: fetch, where or verify")
    p.add_argument("--dest", type=Path, default=None,
                   help="fetch: target folder (default: ~/.cache/safeopt/us101-merges)")
    p.add_argument("--force", action="store_true", help="fetch: download again even if the files are valid")
    p.add_argument("--data", type=Path, default=None, help="where, verify: the data folder (default: the lookup above)")
    p.set_defaults(func=run)


def run(args) -> int:
    from safeopt.merge.data import fetch_data, load_merges, locate_data_source, verify_checksums

    if args.action == "fetch":
        folder = fetch_data(args.dest, force=args.force, log=print)
        print(f"data ready in {folder}")
        return 0
    how, folder = locate_data_source(args.data)
    if args.action == "where":
        print(folder)
        print(f"(found via {how})", file=sys.stderr)  # stdout holds only the path, for scripts
        return 0
    verify_checksums(folder)
    n = len(load_merges(folder, verify=False))
    print(f"{folder}: every checksum ok; {n} merges")
    return 0
