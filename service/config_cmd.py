"""``nashlab config PRESET [--types T1,T2] [--set key=value ...] [--steps N]``: the resolved, validated config.

Prints, as YAML, the config ``nashlab train`` with the same arguments would train: the preset's ``extends``
chain merged, the type configuration applied, the overrides set, every default filled in and, with
``--steps``, every schedule rescaled. Nothing of torch is imported; a bad field is the one-line error
``nashlab train`` gives.
"""

from __future__ import annotations

from service.args import Parser, add_preset_and_overrides, positive_int


def run(args) -> int:
    import yaml

    from configs.budget import scale_to_steps
    from configs.loader import load_config
    from service.train_cmd import device_overrides

    overrides = list(args.set or [])
    if args.data:
        overrides.append(f"data.dataset={args.data}")
    overrides += device_overrides(args.device, args.threads)
    config = load_config(args.preset, overrides, types=args.types)
    if args.steps is not None:
        config = scale_to_steps(config, args.steps)
    print(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False, default_flow_style=None, width=100),
          end="")
    return 0


def add_parser(sub) -> None:
    from configs.loader import list_presets

    p: Parser = sub.add_parser(
        "config", help="print the resolved, validated config of a preset (as train would run it)",
        usage="%(prog)s PRESET [--types T1,T2] [--set KEY=VALUE ...] [--steps N]",
        description="Print the config nashlab train would train with the same arguments, as YAML: extends "
                    "merged, types applied, overrides set, defaults filled in, validated.",
        epilog="presets: " + ", ".join(list_presets()))
    add_preset_and_overrides(p, "a shipped preset name (see below) or a YAML file")
    p.add_argument("--types", metavar="T1,T2", help="the type configuration (e.g. a,na), as for train")
    p.add_argument("--steps", type=positive_int("--steps"), metavar="N",
                   help="every schedule rescaled to N steps, as train --steps N does")
    p.add_argument("--data", help="ground-truth dataset directory (sets data.dataset), as for train")
    p.add_argument("--threads", type=positive_int("--threads"), metavar="N",
                   help="sets trainer.cpu_threads, as for train")
    p.add_argument("--device", help="sets trainer.accelerator, as for train")
    p.set_defaults(func=run)
