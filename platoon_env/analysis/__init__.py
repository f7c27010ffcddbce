"""Episodes and their summaries: :mod:`.episodes` runs a policy in an env and records every step;
:mod:`.metrics` summarises the true errors (RMS, max, steady state)."""
