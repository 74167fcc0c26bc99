"""`pentabot card`: a shipped policy's model card as a recipe: its training config as a file for
`pentabot train --config`, and the card's Reproduce section (command, code revision, bench interval)."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

EXAMPLE = """\
example: retrain pentabot2d_ppo from its card and compare

  pentabot card config pentabot2d_ppo --out ppo2d.yaml
      # writes the card's resolved hyperparameters and prints the command, e.g.
      # pentabot train --scenario 2d --algo ppo --steps-per-phase 2000000 --seed 0 --name ship --config ppo2d.yaml
  git checkout <the card's git revision>     # the code the policy was trained with
  pentabot train --scenario 2d --algo ppo --steps-per-phase 2000000 --seed 0 --name ship --config ppo2d.yaml
  pentabot export runs/2d-ppo-ship --out mine.onnx
  pentabot bench control --scenario 2d --controller mine.onnx --seed 0   # ... seeds 0-4: inside the card's interval?

  pentabot card update pentabot2d_ppo        # (re)write the card's Reproduce section (runs the bench at 5 seeds)
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EXAMPLE
    sub = parser.add_subparsers(dest="card_command", metavar="ACTION")
    p = sub.add_parser("config", help="write a policy card's training config to a file and print the train command")
    p.add_argument("policy", metavar="POLICY", type=ca.text("POLICY", 1000),
                   help="shipped policy name (pentabot2d_ppo), its .onnx or its card .md")
    p.add_argument("--out", default=None, type=ca.output_file("--out", (".yaml", ".yml")),
                   help="config file to write (default <policy>.yaml here)")
    p = sub.add_parser("update", help="(re)write the Reproduce section of shipped policy cards")
    p.add_argument("policies", metavar="POLICY", nargs="+", type=ca.text("POLICY", 1000),
                   help="shipped policy names, .onnx or .md files")
    p.add_argument("--no-interval", action="store_true",
                   help="leave out the bench interval (5 bench control runs per policy)")


def run(args: argparse.Namespace) -> int:
    import shlex

    from pentabot.training.reproduce import update_card, write_card_config

    if args.card_command == "config":
        path, argv = write_card_config(args.policy, args.out)
        print(f"wrote {path}")
        print("reproduce with: " + shlex.join(argv))
        if "--from" in argv:
            print("(a fine-tune: its --from source must exist first; see the card's Reproduce section)")
        return 0
    if args.card_command == "update":
        for policy in args.policies:
            print(f"updated {update_card(policy, with_interval=not args.no_interval)}")
        return 0
    print("choose an action: config or update  (pentabot card --help)")
    return 2
