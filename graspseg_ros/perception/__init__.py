"""The perception pipeline segment -> detect -> match -> select, each stage a registered method."""
