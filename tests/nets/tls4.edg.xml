<?xml version="1.0" encoding="UTF-8"?>
<!-- tls4: a 4-arm traffic light at right angles; W-E 2 lanes per direction, N-S 1 lane; 13.89 m/s.  W-E is the major road (priority 2).
     X_in runs from the arm's end node X into C, X_out back out to X. -->
<edges>
    <edge id="W_in" from="W" to="C" priority="2" numLanes="2" speed="13.89"/>
    <edge id="W_out" from="C" to="W" priority="2" numLanes="2" speed="13.89"/>
    <edge id="E_in" from="E" to="C" priority="2" numLanes="2" speed="13.89"/>
    <edge id="E_out" from="C" to="E" priority="2" numLanes="2" speed="13.89"/>
    <edge id="N_in" from="N" to="C" priority="1" numLanes="1" speed="13.89"/>
    <edge id="N_out" from="C" to="N" priority="1" numLanes="1" speed="13.89"/>
    <edge id="S_in" from="S" to="C" priority="1" numLanes="1" speed="13.89"/>
    <edge id="S_out" from="C" to="S" priority="1" numLanes="1" speed="13.89"/>
</edges>
