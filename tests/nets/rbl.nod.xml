<?xml version="1.0" encoding="UTF-8"?>
<!-- rbl: a 4-arm right-before-left junction at right angles; 1 lane each way; 8.33 m/s (30 km/h) (tests/foreign_nets.py builds it).
     Every arm is 500 m long and two-way. -->
<nodes>
    <node id="C" x="0.00" y="0.00" type="right_before_left"/>
    <node id="W" x="-500.00" y="0.00"/>
    <node id="E" x="500.00" y="0.00"/>
    <node id="N" x="0.00" y="500.00"/>
    <node id="S" x="0.00" y="-500.00"/>
</nodes>
