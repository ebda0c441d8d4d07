"""The emulated autopilot: attitude and position controllers (:mod:`.attitude`, :mod:`.poscontrol`)
calibrated against SITL (:mod:`.calibration`), ArduCopter and PX4 personalities
(:mod:`.personality`), parameters (:mod:`.mavparams`), geofences (:mod:`.fence`) and the flight
logic (:mod:`.vehicle`)."""
