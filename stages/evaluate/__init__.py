"""regrind-evaluate: roll a policy bundle (or the bare reference) out in the tracking env."""
