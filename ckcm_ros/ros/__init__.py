"""What the nodes share: message conversion, QoS, parameters, diagnostics, start-up."""
