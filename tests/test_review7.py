"""Review 7."""
