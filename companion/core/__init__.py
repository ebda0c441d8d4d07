"""The guidance core, pure: frames (:mod:`.frames`), jets of truncated Taylor series (:mod:`.jets`),
the velocity field and its exact time derivatives (:mod:`.field`), the nested-saturation law
(:mod:`.control`).  numpy and numba only: no I/O, no MAVLink, no asyncio."""
