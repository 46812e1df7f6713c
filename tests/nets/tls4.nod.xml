<?xml version="1.0" encoding="UTF-8"?>
<!-- tls4: a 4-arm traffic light at right angles; W-E 2 lanes per direction, N-S 1 lane; 13.89 m/s (tests/foreign_nets.py builds it).
     Every arm is 500 m long and two-way. -->
<nodes>
    <node id="C" x="0.00" y="0.00" type="traffic_light"/>
    <node id="W" x="-500.00" y="0.00"/>
    <node id="E" x="500.00" y="0.00"/>
    <node id="N" x="0.00" y="500.00"/>
    <node id="S" x="0.00" y="-500.00"/>
</nodes>
