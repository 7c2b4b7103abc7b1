"""Flight data for Foxglove: MCAP export (:mod:`quadadrc.export.mcap`) and a live
WebSocket view (:mod:`quadadrc.export.live`) on the same channels
(:mod:`quadadrc.export.channels`). Needs the optional extra ``quadadrc[foxglove]``;
importing this package does not."""
