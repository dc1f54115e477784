"""The level policy: from a trained partition to traversable / risky / non-traversable."""
