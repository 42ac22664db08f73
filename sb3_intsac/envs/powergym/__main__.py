"""``python -m sb3_intsac.envs.powergym download|verify``: fetch or check PowerGym's circuit data.

Exit codes: 0 done, 1 a download or a check failed, 2 a usage or input error (a bad option, no such folder).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_intsac.envs.powergym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    dl = sub.add_parser("download", help="download every data file (pinned upstream commit) and verify it")
    dl.add_argument("--dest", default=None, help="target folder (default: the per-user cache)")
    dl.add_argument("--url", default=None, help=f"base URL (default: ${data.URL_ENV_VAR}, else upstream on GitHub)")
    dl.add_argument("--timeout", type=float, default=30.0, help="seconds before a stalled download is given up")
    dl.add_argument("--deadline", type=float, default=600.0, help="seconds for the whole download (default 600)")
    ve = sub.add_parser("verify", help="check a data folder against the manifest")
    ve.add_argument("folder", nargs="?", default=None, help=f"default: ${data.DATA_ENV_VAR}, else the user cache")
    args = parser.parse_args(argv)
    if args.command == "verify" and args.folder is not None and not Path(args.folder).expanduser().is_dir():
        parser.error(f"argument folder: {args.folder} is not a folder")
    if args.command == "download" and args.url is not None:
        try:
            data.check_base_url(args.url)
        except ValueError as exc:
            parser.error(f"argument --url: {exc}")
    try:
        if args.command == "download":
            root = data.fetch(args.dest, base_url=args.url, timeout=args.timeout, deadline=args.deadline)
            print(f"PowerGym data ready in {root}")
            print(f"(point {data.DATA_ENV_VAR} there, or leave it unset to use the user cache)")
        else:
            root = data.find_data_dir(args.folder, download=False)
            absent = data.verify_all(root)
            print(f"{root}: all files match the manifest" + (f"; absent optional files: {absent}" if absent else ""))
            unlisted = data.unlisted_files(root)
            if unlisted:
                print(
                    f"error: {len(unlisted)} file(s) under {root / 'systems'} are not in the manifest (the envs "
                    f"do not read them; remove them for a clean copy): {', '.join(unlisted)}",
                    file=sys.stderr,
                )
                return 1
    except (data.PowerGymDataError, data.PowerGymDownloadError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
