<!-- nametk review config, version 2 (toolkit/annotate/configs.py names every tag below).
     One task per trial (or per instruction of a dataset): the instruction, the image of the view it
     was given for, and I-MDETR's reading as a prediction to correct. A trial that no physics judged
     (imported from a real robot) also asks for its outcome: the choices come from the task's
     `outcomes` (success and the failure kinds of its trial kind); other tasks list none. -->
<View>
  <Header value="$title"/>
  <Image name="image" value="$image" zoom="true" zoomControl="true" rotateControl="false"/>
  <RectangleLabels name="boxes" toName="image" strokeWidth="2">
    <Label value="src" background="#d62728" hotkey="q"/>
    <Label value="dst" background="#1f77b4" hotkey="w"/>
    <Label value="object_to_be_named" background="#2ca02c" hotkey="e"/>
    <Label value="candidate" background="#7f7f7f" hotkey="r"/>
  </RectangleLabels>
  <Text name="instruction" value="$text" granularity="symbol"/>
  <Labels name="entities" toName="instruction">
    <Label value="name" background="#9467bd" hotkey="1"/>
    <Label value="object_to_be_named" background="#2ca02c" hotkey="2"/>
    <Label value="src" background="#d62728" hotkey="3"/>
    <Label value="dst" background="#1f77b4" hotkey="4"/>
  </Labels>
  <Relations>
    <Relation value="refers_to"/>
  </Relations>
  <Header value="Instruction class" size="5"/>
  <Choices name="instruction_class" toName="instruction" choice="single" required="true" showInline="true">
    <Choice value="naming-object"/>
    <Choice value="pick-and-place"/>
    <Choice value="instruction-not-supported"/>
  </Choices>
  <Header value="Ambiguity" size="5"/>
  <Choices name="ambiguity" toName="instruction" choice="single" required="true" showInline="true">
    <Choice value="unambiguous"/>
    <Choice value="multiple_candidates"/>
    <Choice value="incorrect_reference"/>
  </Choices>
  <Header value="$outcome_prompt" size="5"/>
  <Choices name="outcome" toName="instruction" choice="single" showInline="true" value="$outcomes"/>
  <View visibleWhen="choice-selected" whenTagName="ambiguity"
        whenChoiceValue="multiple_candidates,incorrect_reference">
    <Header value="Ambiguous: draw the src / dst (or object_to_be_named) box on the object you guess was meant, and a candidate box on each other object the phrase could mean." size="6"/>
  </View>
</View>
