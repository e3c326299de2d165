"""Start SADiff Studio: ``python server.py [--host 127.0.0.1] [--port 8080]``, then open the printed URL."""

from __future__ import annotations

import argparse

import sadiff_core  # noqa: F401  (sets MUJOCO_GL=egl before MuJoCo loads)
from app.config import StudioConfig
from app.door import read_token
from app.studio import StudioApp


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="SADiff Studio: plan robot manipulation from language, in the browser.")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument("--task", default="", help="task a new tab opens on (default: the first registered)")
    p.add_argument("--seed", type=int, default=0, help="seed a new tab opens on (default 0)")
    p.add_argument("--variant", default="train", help="variant a new tab opens on (default train)")
    p.add_argument(
        "--no-shadows",
        action="store_true",
        help="draw the 3D view without shadows (much faster where WebGL runs in software)",
    )
    p.add_argument(
        "--decomposer-url",
        default="",
        help="OpenAI-compatible endpoint (e.g. http://127.0.0.1:8000/v1) that decomposes compound "
        "instructions; default: the offline rule-based decomposer. A bearer token, if needed, "
        "goes in $SADIFF_DECOMPOSER_API_KEY",
    )
    p.add_argument("--decomposer-model", default="default", help="model name sent to --decomposer-url")
    p.add_argument(
        "--zenoh",
        action="store_true",
        help="join Zenoh to forward plans to executors (sadiff-executor); off by default",
    )
    p.add_argument(
        "--zenoh-port", type=int, default=7447, help="loopback port the studio listens on for executors (default 7447)"
    )
    p.add_argument(
        "--zenoh-config",
        default="",
        help="a Zenoh JSON5 configuration instead of loopback (TLS, authentication: docs/zenoh.md)",
    )
    p.add_argument(
        "--perception",
        choices=("privileged", "observed"),
        default="privileged",
        help="suite scenes' boxes and masks: from the simulator's segmentation (default), or observed "
        "(a detector's noisy boxes, masks from depth inside them: what a real robot perceives)",
    )
    p.add_argument(
        "--no-warm-up",
        action="store_true",
        help="listen at once and load the flow model at the first plan (default: load it and plan the "
        "first scene once before listening, so the first plan is as fast as any)",
    )
    p.add_argument(
        "--token-file",
        default="",
        help="a file whose first line is the access token (at least 16 characters) browsers must give; "
        "else $SADIFF_STUDIO_TOKEN. Required when --host is not a loopback address",
    )
    p.add_argument("--max-tabs", type=int, default=16, help="tabs open at once (default 16; 0: no cap)")
    p.add_argument(
        "--max-plans-per-minute", type=int, default=30, help="plans a tab may start a minute (default 30; 0: no cap)"
    )
    p.add_argument("--max-upload-mib", type=float, default=32.0, help="largest file a tab may upload (default 32)")
    args = p.parse_args(argv)
    try:
        config = StudioConfig(
            host=args.host,
            port=args.port,
            task=args.task,
            seed=args.seed,
            variant=args.variant,
            shadows=not args.no_shadows,
            decomposer_url=args.decomposer_url,
            decomposer_model=args.decomposer_model,
            zenoh=args.zenoh or bool(args.zenoh_config),
            zenoh_port=args.zenoh_port,
            zenoh_config=args.zenoh_config,
            perception=args.perception,
            warm_up=not args.no_warm_up,
            max_tabs=args.max_tabs,
            max_plans_per_minute=args.max_plans_per_minute,
            max_upload_mib=args.max_upload_mib,
            token=read_token(args.token_file),
        )
        app = StudioApp(config)
    except ValueError as e:  # DoorError and TaskError among them
        p.error(str(e))
    app.serve_forever()


if __name__ == "__main__":
    main()
