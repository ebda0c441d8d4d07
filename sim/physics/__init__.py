"""The plant: airframe parameters (:mod:`.params`), the rigid body with rotors (:mod:`.plant`),
wind, noise and battery (:mod:`.environment`)."""
