"""The topic contract and its codecs (numpy and yaml only): topics.yaml, its loader, wire, params, share."""
