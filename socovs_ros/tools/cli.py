"""What every command-line tool shares: one-line argument errors (exit 2, no usage dump, no traceback)."""
import argparse


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (exit 2) instead of usage + message."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message}\n')
