"""The world abts simulates: scenario files, SUMO networks (generated or read), sites, the vehicle model, the libsumo
stepper."""
