<?xml version="1.0" encoding="UTF-8"?>
<!-- skew60: two two-way roads cross at 60 degrees at the priority junction C (tests/foreign_nets.py builds it).
     Every approach is split, 135 m from C, into an 85 m upstream edge and a 50 m approach edge at the plain
     priority nodes W1, E1, N1, S1 (the approach edge keeps about 40 m of lane before the stop line);
     every exit runs 500 m from C to X_end. -->
<nodes>
    <node id="C" x="0.00" y="0.00" type="priority"/>
    <!-- west arm (the minor road, along the x axis) -->
    <node id="W0" x="-135.00" y="0.00"/>
    <node id="W1" x="-50.00" y="0.00" type="priority"/>
    <node id="W_end" x="-500.00" y="0.00"/>
    <!-- east arm -->
    <node id="E0" x="135.00" y="0.00"/>
    <node id="E1" x="50.00" y="0.00" type="priority"/>
    <node id="E_end" x="500.00" y="0.00"/>
    <!-- north arm (the major road, at 60 degrees to the x axis) -->
    <node id="N0" x="67.50" y="116.91"/>
    <node id="N1" x="25.00" y="43.30" type="priority"/>
    <node id="N_end" x="250.00" y="433.01"/>
    <!-- south arm: S_up heads 85 degrees from the x axis; S_in bends 25 degrees to arrive at 60 degrees -->
    <node id="S0" x="-26.36" y="-130.39"/>
    <node id="S1" x="-18.95" y="-45.71" type="priority"/>
    <node id="S_end" x="-58.17" y="-494.00"/>
</nodes>
