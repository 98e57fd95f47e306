"""regrind-inspect: describe and validate any regrind artifact."""
