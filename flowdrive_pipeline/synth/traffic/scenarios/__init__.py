"""Interactive scenarios made to happen around the expert ego, at configured rates.

    director.direct_scenarios(sim, poses, occupied)   # every 10 Hz step (world.plan_step)

Each kind is *armed* at random (a Poisson rate per minute of driving), then made to happen where
the ego will meet it. Whatever is added appears >= `SPAWN_CLEAR` m from the ego, beyond the
sensors' and annotations' reach, so nothing pops into view:
- `cut_in`: a vehicle of the neighbouring lane moves into the ego's lane a little ahead of it
  (closer when it is as fast as the ego, further when slower); when none is near, a slow car is
  placed ahead in the neighbouring lane for the ego to catch up with.
- `lead_brake`: the ego's leader brakes at 4.5-6.5 m/s^2 to (almost) a stop, only where the ego
  can still stop behind it; when it has no leader, a slow one is placed ahead.
- `jaywalker`: a pedestrian crosses the road mid-block ahead of the ego, stepping out when the
  ego can still stop comfortably (right behind a car passing first, as people do);
  `occluded_share` of them wait between two parked cars.
  Drivers brake for where a walking jaywalker will be `ANTICIPATE` s on, so it steps out
  20-60 m ahead of the ego, inside the annotated 60 m while still hidden.
- `blocked_lane`: a cone zone, a broken-down car or a double-parked car (leaves after 10-30 s)
  in the ego's lane ahead; the ego changes lanes around it or waits behind.
- `carpark_exit`: a car parked in the parking strip (a carpark area) ahead pulls out into the
  lane when the gap to the vehicle behind allows it.
- unprotected left turns: the ego picks left turns `left_weight` times as often as a right turn
  and gets an oncoming car, timed so the ego turns in the gap in front of it, in
  `oncoming_share` of them.
Traffic also changes lanes at random (`traffic_lane_changes` per vehicle-minute) and to get past
a blockage. Every scripted manoeuvre checks that the vehicles around can stop in time; the tags
(synth/output/tags.py) record what the log then shows.

Modules: `state` (rates, the director's state, shared placement), `leaders` (cut-in, lead
brake), `obstacles` (blocked lanes, carpark exits), `jaywalkers`, `left_turns`, `lane_changes`,
`director` (arming, placing and triggering each kind).
"""
