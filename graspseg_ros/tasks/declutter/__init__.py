"""The declutter task: rules, episode loop, report."""
