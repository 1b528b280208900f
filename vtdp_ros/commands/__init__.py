"""Subcommands of the `vtdp` CLI; see vtdp_ros/cli.py for the registration protocol."""
