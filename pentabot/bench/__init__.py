"""pentabot.bench: every benchmark of `pentabot bench`, one module each; they print figures
(medians over repeats, ratios against a baseline measured in the same run)."""
