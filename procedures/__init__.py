"""What a user runs: campaigns, acceptance tests, health replays, and the ``isobench`` command."""
