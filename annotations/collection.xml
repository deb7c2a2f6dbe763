<!-- nametk collection config, version 1 (toolkit/annotate/configs.py names every tag below).
     One task per table scene (and slot): its four views; the annotator writes a pick-and-place
     instruction for the robot, as the paper's volunteers did, then boxes what is to be picked (src)
     and where it goes (dst) in ONE view, the view the instruction was written for. -->
<View>
  <Header value="$title"/>
  <Header value="Write one instruction for the robot that picks one object and puts it on or in another. Then, in the view you wrote it for, draw a src box on the object to pick and a dst box on where it goes." size="6"/>
  <TextArea name="instruction" toName="front" required="true" maxSubmissions="1" editable="true"
            placeholder="e.g. put the green apple in the wooden bowl" rows="2"/>
  <View style="display: grid; grid-template-columns: 1fr 1fr; column-gap: 8px">
    <View>
      <Header value="front" size="6"/>
      <Image name="front" value="$front"/>
      <RectangleLabels name="front_boxes" toName="front">
        <Label value="src" background="#d62728"/>
        <Label value="dst" background="#1f77b4"/>
      </RectangleLabels>
    </View>
    <View>
      <Header value="back" size="6"/>
      <Image name="back" value="$back"/>
      <RectangleLabels name="back_boxes" toName="back">
        <Label value="src" background="#d62728"/>
        <Label value="dst" background="#1f77b4"/>
      </RectangleLabels>
    </View>
    <View>
      <Header value="left" size="6"/>
      <Image name="left" value="$left"/>
      <RectangleLabels name="left_boxes" toName="left">
        <Label value="src" background="#d62728"/>
        <Label value="dst" background="#1f77b4"/>
      </RectangleLabels>
    </View>
    <View>
      <Header value="right" size="6"/>
      <Image name="right" value="$right"/>
      <RectangleLabels name="right_boxes" toName="right">
        <Label value="src" background="#d62728"/>
        <Label value="dst" background="#1f77b4"/>
      </RectangleLabels>
    </View>
  </View>
</View>
