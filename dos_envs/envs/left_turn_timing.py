"""How the hidden oncoming car of an unprotected left turn is timed to meet the ego (design §2): the ego's
predicted launch and the car's limits. #3 (`left_turn`) and DOS-Town's `OncomingBehindTruck`
(`town_scenarios`) both pace their car by these, so the town's instance is tuned as #3 is; they live here so
that neither scenario imports the other."""
from __future__ import annotations

# [m/s^2], [m/s] the predicted launch of an ego that has not moved yet: between a careful launch (2 m/s^2)
# and full throttle (4 m/s^2), so that the car can slow for the one and catch up with the other
LAUNCH_ACCEL, TURN_SPEED = 3.0, 8.0
# [m/s^2], [m/s] an ego speeding up harder than this is predicted to go on to the higher speed: a full-throttle
# launch does not ease off at the turn's comfortable speed (and the speed-limit rule judges it beyond that)
FULL_THROTTLE, FULL_THROTTLE_SPEED = 3.0, 10.0
# [m/s], [m/s^2] what the synchronised car may slow to or speed up to, and how hard it may speed up: enough to
# meet any lawful launch, down to a wait at the line that the twin's minimum-speed rule does not excuse
HAZARD_SPEED_RANGE = (5.0, 20.0)
HAZARD_MAX_ACCEL = 6.0
# [m] the car is synchronised with the ego's centre this far past the conflict point: it meets the ego's side
# as the ego crosses its lane, so an ego that only sees it emerge from the shadow cannot stop short of it
MEET_OFFSET = 3.5
