"""Topic inspection: list, echo, hz, bw, info, pub and the live-graph check against the contract."""
