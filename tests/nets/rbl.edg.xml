<?xml version="1.0" encoding="UTF-8"?>
<!-- rbl: a 4-arm right-before-left junction at right angles; 1 lane each way; 8.33 m/s (30 km/h).
     X_in runs from the arm's end node X into C, X_out back out to X. -->
<edges>
    <edge id="W_in" from="W" to="C" priority="1" numLanes="1" speed="8.33"/>
    <edge id="W_out" from="C" to="W" priority="1" numLanes="1" speed="8.33"/>
    <edge id="E_in" from="E" to="C" priority="1" numLanes="1" speed="8.33"/>
    <edge id="E_out" from="C" to="E" priority="1" numLanes="1" speed="8.33"/>
    <edge id="N_in" from="N" to="C" priority="1" numLanes="1" speed="8.33"/>
    <edge id="N_out" from="C" to="N" priority="1" numLanes="1" speed="8.33"/>
    <edge id="S_in" from="S" to="C" priority="1" numLanes="1" speed="8.33"/>
    <edge id="S_out" from="C" to="S" priority="1" numLanes="1" speed="8.33"/>
</edges>
