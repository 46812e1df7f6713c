<?xml version="1.0" encoding="UTF-8"?>
<!-- skew60: the major road S-N (priority 2) crosses the minor road W-E (priority 1) at 60 degrees.
     Into C: X_up (85 m) then X_in (50 m, about 40 m of lane); out of C: X_out (500 m).
     One lane each way, 13.89 m/s.  S_in is curved: 30 m of arc from heading 85 to 60 degrees, then 20 m
     straight into C, so its last segment (what a crossing-angle check reads) is straight. -->
<edges>
    <!-- minor road, W-E -->
    <edge id="W_up" from="W0" to="W1" priority="1" numLanes="1" speed="13.89"/>
    <edge id="W_in" from="W1" to="C" priority="1" numLanes="1" speed="13.89"/>
    <edge id="W_out" from="C" to="W_end" priority="1" numLanes="1" speed="13.89"/>
    <edge id="E_up" from="E0" to="E1" priority="1" numLanes="1" speed="13.89"/>
    <edge id="E_in" from="E1" to="C" priority="1" numLanes="1" speed="13.89"/>
    <edge id="E_out" from="C" to="E_end" priority="1" numLanes="1" speed="13.89"/>
    <!-- major road, S-N; the south arm is curved both ways -->
    <edge id="N_up" from="N0" to="N1" priority="2" numLanes="1" speed="13.89"/>
    <edge id="N_in" from="N1" to="C" priority="2" numLanes="1" speed="13.89"/>
    <edge id="N_out" from="C" to="N_end" priority="2" numLanes="1" speed="13.89"/>
    <edge id="S_up" from="S0" to="S1" priority="2" numLanes="1" speed="13.89"/>
    <edge id="S_in" from="S1" to="C" priority="2" numLanes="1" speed="13.89"
          shape="-18.95,-45.71 -18.34,-40.75 -17.36,-35.85 -16.03,-31.03 -14.35,-26.32 -12.34,-21.74 -10.00,-17.32 0.00,0.00"/>
    <edge id="S_out" from="C" to="S_end" priority="2" numLanes="1" speed="13.89"
          shape="0.00,0.00 -10.00,-17.32 -12.34,-21.74 -14.35,-26.32 -16.03,-31.03 -17.36,-35.85 -18.34,-40.75 -18.95,-45.71 -58.17,-494.00"/>
</edges>
