"""What every command-line tool shares: one-line argument errors (exit 2, no usage dump, no traceback),
naming the nearest known option of a misspelt one."""
import argparse
import difflib
import re


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (exit 2) instead of usage + message."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}{self._nearest(message)}\n')

    def _nearest(self, message: str) -> str:
        """'; did you mean --x?' when the first unrecognized argument is an option close to a known one."""
        match = re.match(r'unrecognized arguments: (-\S+)', message)
        if match is None:
            return ''
        flag = match.group(1).split('=')[0]
        nearest = difflib.get_close_matches(flag, sorted(self._option_string_actions), n=1, cutoff=0.6)
        return f'; did you mean {nearest[0]}?' if nearest else ''
