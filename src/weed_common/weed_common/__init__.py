"""Helpers shared by every weedbot node (QoS, diagnostics, parameters, CDR headers, stamp pairing, main())."""
