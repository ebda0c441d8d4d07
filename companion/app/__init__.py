"""The application: ``companion fly`` (:mod:`.flight`, its phases :mod:`.phases`), the flight
log (:mod:`.flightlog`), figures (:mod:`.plots`), offline simulation (:mod:`.simulate`), the
compile-ahead warm-up (:mod:`.warmup`) and the command line (:mod:`.cli`)."""
