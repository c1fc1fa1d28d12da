"""What moves, simulated at 10 Hz on the map: pedestrians and static objects, the vehicle fleet
(IDM car following, junction right of way, lane changes), the expert ego, the interactive
scenarios set up around it, and the world loop that records one log."""
