"""The interaction loop, the protocol, simulated participants, storage, recordings and analysis."""
