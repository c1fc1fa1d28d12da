"""Interactive scenarios made to happen around the expert ego, at configured rates."""
