"""What every node shares: endpoints, QoS, messages, guards, diagnostics, lifecycle, parameters, executors."""
