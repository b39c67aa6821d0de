"""Command-line tools (socovs-sim, socovs-compare, socovs-track, socovs-demo) and plotting."""
