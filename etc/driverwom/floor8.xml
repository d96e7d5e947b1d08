<?xml version="1.0" ?>
<!-- Floor eight of the Control Engineering group, Univ. of Twente (report figure 3.2, listing B.1).
     Coordinates in centimetres as listing B.1 writes them; Freq in Hz as in listing B.1.
     Everything after <Power> is an optional driverwom extension; the 2008 program ignored it. -->
<AP-config units="cm" environment="office">
  <AP>
    <ID>00:07:0E:15:A4:90</ID>
    <Name>AP-8242</Name>
    <Desc>Hallway, by room 8242</Desc>
    <X>1612</X>
    <Y>992</Y>
    <Z>200</Z>
    <AntenneGain>2</AntenneGain>
    <Power>20</Power>
    <Freq>2437000000</Freq>
  </AP>
  <AP>
    <ID>00:07:0E:15:A0:00</ID>
    <Name>AP-8252</Name>
    <Desc>Hallway, by room 8252</Desc>
    <X>3720</X>
    <Y>992</Y>
    <Z>200</Z>
    <AntenneGain>2</AntenneGain>
    <Power>20</Power>
    <Freq>2462000000</Freq>
  </AP>
  <AP>
    <ID>00:17:31:D6:94:F5</ID>
    <Name>AP-Lab</Name>
    <Desc>Control Engineering lab</Desc>
    <X>2728</X>
    <Y>372</Y>
    <Z>120</Z>
    <AntenneGain>2</AntenneGain>
    <Power>20</Power>
    <Freq>2412000000</Freq>
  </AP>
  <Receiver gain="2"/>
  <!-- The hallway runs along y = 9.92 m; the lab lies south of its wall at y = 8 m. -->
  <Walls>
    <Wall x1="1000" y1="800" x2="4500" y2="800" loss="6"/>
  </Walls>
  <Zones>
    <Zone name="Hallway">
      <Point x="1000" y="800"/><Point x="4500" y="800"/>
      <Point x="4500" y="1200"/><Point x="1000" y="1200"/>
    </Zone>
    <Zone name="Lab">
      <Point x="2000" y="0"/><Point x="3500" y="0"/>
      <Point x="3500" y="800"/><Point x="2000" y="800"/>
    </Zone>
  </Zones>
  <Places>
    <Place name="Workplace by door (8242)" x="1700" y="900"/>
    <Place name="Recharger" x="2600" y="200"/>
  </Places>
</AP-config>
