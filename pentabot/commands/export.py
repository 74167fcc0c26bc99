"""`pentabot export`: a trained run's policy to ONNX.

Normalization and action scaling are in the graph; metadata is attached.
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN", nargs="?", default=None, type=ca.input_dir("run folder"),
                        help="run folder made by `pentabot train`")
    parser.add_argument(
        "--policy", metavar="POLICY.onnx", default=None, type=ca.input_file("--policy"),
        help="instead of a RUN: rewrite this exported policy file into --out, without the no-op graph nodes "
        "exports before this version left (the same outputs, ~25 %% less onnxruntime time per control period), "
        "and with --load-adapt's setting if given",
    )
    parser.add_argument("--out", required=True, type=ca.output_file("--out", (".onnx",)), help="output POLICY.onnx")
    parser.add_argument("--model", choices=("best", "final", "latest"), default="best",
                        help="which saved model (default best)")
    parser.add_argument("--no-check", action="store_true", help="skip the onnxruntime parity check after export")
    parser.add_argument(
        "--card", metavar="CARD.md", default=None, type=ca.output_file("--card"),
        help="also run `pentabot bench control` on the policy and write its model card here",
    )
    parser.add_argument("--card-notes", metavar="TEXT", default="",
                        type=ca.text("--card-notes", 10000, allow_empty=True),
                        help="a Notes section for the model card")
    parser.add_argument(
        "--card-seeds",
        metavar="S,S,...",
        default=None,
        type=ca.integer_list(0, 2**32 - 1, example="0,1,2,3,4"),
        help="target-sequence seeds of the card's `pentabot bench control` runs, e.g. 0,1,2,3,4 (default: its default)",
    )
    parser.add_argument(
        "--no-robust", action="store_true", help="leave the robustness matrix (`pentabot bench robust`) out of the card"
    )
    parser.add_argument(
        "--robust-args",
        metavar="ARGS",
        default="",
        type=ca.text("--robust-args", 1000, allow_empty=True),
        help="extra flags for the card's `pentabot bench robust`, e.g. '--seeds 4'",
    )
    parser.add_argument(
        "--load-adapt",
        metavar="SETTINGS",
        default=None,
        type=ca.text("--load-adapt", 200),
        help="run the policy with an adaptive load gain on its duty (pentabot/model/controllers/load_adapt.py), "
        "e.g. 'rate 200 vel 0.05 clip 0.01 min 0.5 max 3'; stored in the ONNX metadata. Default: the one the "
        "run's fine-tune source ran with (`train --from`), if any; 'off' for none",
    )
    parser.add_argument(
        "--archive",
        metavar="RUN.zip",
        default=None,
        type=ca.output_file("--archive", suffixes=(".zip",)),
        help="also pack the exported model's run checkpoint (model, config, meta) here, for `pentabot train --from` "
        "(shipped ones live in pentabot/policies/runs/)",
    )


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pentabot.errors import UsageError
    from pentabot.extras import TRAIN_MODULES, require

    if (args.run_dir is None) == (args.policy is None):  # before the training extra's imports (seconds)
        raise UsageError("give a RUN folder to export, or --policy POLICY.onnx to rewrite (one of the two)")
    require("train", TRAIN_MODULES, "pentabot export")
    if args.policy is not None:
        return _rewrite_policy(args)
    from pentabot.training.export import PARITY_TOL, export_run, load_run_model, max_parity_error
    from pentabot.training.policy_graph import build_policy_graph
    from pentabot.training.run_folder import open_run

    extra = {}
    adapt = args.load_adapt
    if adapt is None:
        inherited = open_run(args.run_dir).meta.get("load_adapt")
        if inherited:
            adapt = str(inherited)
            print(f"load gain '{adapt}' from the run (the one it trained with, or its fine-tune source's; "
                  "--load-adapt off drops it)")
    if adapt and adapt.strip().lower() != "off":
        from pentabot.model.controllers.onnx_policy import LOAD_ADAPT_KEY

        extra[LOAD_ADAPT_KEY] = _load_adapt_text(adapt)
    out, meta = export_run(args.run_dir, args.out, args.model, extra_metadata=extra)
    print(f"wrote {out}")
    for k, v in meta.items():
        print(f"  {k} = {v}")
    if not args.no_check:
        run_folder = open_run(args.run_dir)
        model, vecnorm = load_run_model(run_folder, args.model)
        graph = build_policy_graph(model, vecnorm)
        obs_dim = int(np.prod(model.observation_space.shape))
        obs = np.random.default_rng(0).normal(0.0, 1.0, (10_000, obs_dim)).astype(np.float32)
        err = max_parity_error(graph, out, obs)
        print(f"parity torch vs onnxruntime over 10000 observations: max abs diff {err:.2e}")
        if err > PARITY_TOL:
            from pentabot.errors import PentabotError

            raise PentabotError(f"exported graph differs from the torch policy by {err:.2e} "
                                f"(> {PARITY_TOL:.0e}, a tenth of a PWM count); do not ship it")
    if args.card:
        from pentabot.training.model_card import write_model_card

        import shlex

        card = write_model_card(
            args.run_dir,
            out,
            args.card,
            notes=args.card_notes,
            bench_extra=None if args.card_seeds is None else [["--seed", str(s)] for s in args.card_seeds],
            robust=not args.no_robust,
            robust_extra=shlex.split(args.robust_args),
        )
        print(f"wrote {card}")
    if args.archive:
        from pentabot.training.run_archive import pack_run

        print(f"wrote {pack_run(args.run_dir, args.archive, args.model)}")
    return 0


def _load_adapt_text(text: str) -> str:
    """--load-adapt's settings in their canonical text (the ONNX metadata value)."""
    from pentabot.errors import UsageError
    from pentabot.model.controllers.load_adapt import LoadAdaptSettings

    try:
        return LoadAdaptSettings.from_text(text).to_text()
    except ValueError as exc:
        raise UsageError(f"--load-adapt: {exc}") from None


def _rewrite_policy(args: argparse.Namespace) -> int:
    """`export --policy`: the file's graph without its no-op nodes, its metadata kept (or --load-adapt's)."""
    from pentabot.errors import UsageError
    from pentabot.model.controllers.onnx_policy import LOAD_ADAPT_KEY
    from pentabot.training.export import relean_policy

    only_run = [flag for flag, given in (("--card", args.card), ("--archive", args.archive),
                                         ("--no-check", args.no_check), ("--model", args.model != "best")) if given]
    if only_run:
        raise UsageError(f"{', '.join(only_run)} need a RUN folder, not --policy")
    changes: dict[str, str | None] = {}
    if args.load_adapt is not None:
        off = args.load_adapt.strip().lower() == "off"
        changes[LOAD_ADAPT_KEY] = None if off else _load_adapt_text(args.load_adapt)
    out, removed, _ = relean_policy(args.policy, args.out, changes)
    what = f"removed {len(removed)} no-op node(s) ({', '.join(removed)})" if removed else "no no-op nodes to remove"
    print(f"wrote {out}: {what}; outputs checked identical on 4096 observations")
    return 0
