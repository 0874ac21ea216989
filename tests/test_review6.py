"""Review 6 (placeholder while the mutations run for the first time)."""


def test_placeholder() -> None:
    pass
