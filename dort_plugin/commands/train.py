"""``dort train CONFIG``: train a detector (single process, or DDP under ``torchrun``)."""
from __future__ import annotations

import gc
import signal
import sys


def add_parser(subparsers) -> None:
    from dort_plugin.engine.launch import add_config_arguments
    p = subparsers.add_parser("train", help="train a detector from a config",
                              description="Train a detector. Under `torchrun --nproc_per_node=N` it "
                                          "trains with DDP (gloo on CPU, nccl on GPU).")
    add_config_arguments(p)
    p.add_argument("--resume", nargs="?", const=True, default=None, metavar="CKPT",
                   help="resume exactly from CKPT, or from WORK_DIR/latest.pth when no path is given")
    p.add_argument("--amp", action="store_true",
                   help="mixed-precision training (optim_wrapper.amp=True): float16 autocast on CUDA, "
                        "bfloat16 on the CPU")
    p.set_defaults(func=run)


def run(args) -> int:
    from dort_plugin.engine.launch import load_config
    from dort_plugin.engine.runner import Runner, TrainingInterrupted
    from dort_plugin.utils import dist

    cfg = load_config(args)
    if args.amp:
        cfg.setdefault("optim_wrapper", {})["amp"] = True
    runner = Runner(cfg, work_dir=cfg.work_dir, seed=args.seed, resume=args.resume, device=args.device,
                    progress=not args.no_progress)
    main = dist.is_main_process()
    resume_hint = f"continue with `dort train {args.config} --work-dir {runner.work_dir} --resume`"
    try:
        runner.train()
        # Every rank reaches the end before the group goes: a rank that tears gloo down while the
        # main one still writes the last checkpoint can abort ("terminate called without an
        # active exception"). Only on success: after an error the peers may never arrive.
        dist.barrier()
    except KeyboardInterrupt:
        if main:
            print(f"\ninterrupted: checkpoint saved to {runner.work_dir / 'latest.pth'}; {resume_hint}")
        return 130
    except TrainingInterrupted as stop:
        if main:
            print(f"interrupted by {signal.Signals(stop.signum).name} at iteration {runner.iter}: "
                  f"checkpoint saved to {stop.checkpoint}; {resume_hint}", file=sys.stderr)
        return 128 + stop.signum  # as a shell reports a process killed by that signal
    finally:
        work_dir = runner.work_dir
        # The DDP wrapper's reducer holds the process group: free it (and the runner, whose hooks
        # refer back to it) while the interpreter is whole, so that destroying the group joins
        # gloo's threads now, not during the interpreter's teardown, where they can abort
        # ("terminate called without an active exception").
        del runner
        gc.collect()
        dist.cleanup()
    if main:
        print(f"training finished: {work_dir / 'latest.pth'}")
    return 0
