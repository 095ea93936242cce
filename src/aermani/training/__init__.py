"""Lightning training of residual models (imports Lightning; not used by the runtime)."""
