"""The help format of every command line of the project (``python -m planner``, ``gcs``): its
own module, so that the planner's CLI and its ``plan`` subcommand both use it and neither imports
the other."""
from __future__ import annotations

import argparse


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Option help ends with "(default: ...)" where there is a default worth saying (not for
    required options, flags or options that are off unless given)."""

    def _get_help_string(self, action):
        if any(action.default is v for v in (None, False, argparse.SUPPRESS)) or action.required or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)
