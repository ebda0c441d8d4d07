"""The MAVLink edge: the sans-I/O session (:mod:`.session`), transports (:mod:`.link`), the two
backends the application flies through (:mod:`.backends`, :mod:`.mavsdk_backend`) and the tlog
writer (:mod:`.tlog`).  Used by the application only."""
