"""The CAN contract: ``pss.dbc``, range-checked codec, E2E protection and the bus factory."""
