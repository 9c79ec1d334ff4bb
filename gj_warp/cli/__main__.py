"""``python -m gj_warp.cli COMMAND [ARGS]``: the ``gj-warp`` command without its installed script (e.g. under torchrun)."""

from gj_warp.cli import main

if __name__ == "__main__":
    main()
