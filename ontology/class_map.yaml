# Names that object detectors and datasets use -> class of kitchen.owl.
#
# Read by pbd_bt.ontology (Ontology.resolve). Matching ignores case, spaces, underscores and
# hyphens ("Watering_Can" == "watering can" == "WateringCan"); an instance id such as
# "bottel_1" or "bowl_2" resolves through its name without the trailing "_<number>"; and a name
# with adjectives in front ("black tray", "small box") falls back to its last word(s) ("tray").
# The OWL class names and their rdfs:labels match without being listed here, so this file only
# needs the detector/dataset vocabulary. Each name may map to one class only: a name listed under
# two classes, or one that is another class's name or label, is an error.
#
# Sources: COCO 2017 class names (id in brackets), KIT Bimanual Actions object classes
# (Dreher et al. 2020; its data spells bottle "bottel"), the paper's scenarios, and the
# descriptive names of the development videos.
#
# COCO classes deliberately left out (no track, never an action's object): the demonstrator
# (person), furniture, appliances and electronics that stand on or by a table but are not picked
# or placed by one hand (chair, couch, bed, toilet, tv, laptop, keyboard, microwave, oven,
# toaster, sink, refrigerator), objects that are not on a table in such demonstrations (vehicles,
# animals, street objects, bags, umbrella, tie, sports gear but the ball, hair drier), clock (mostly
# a wall clock in the background) and frisbee (often a plate seen edge-on).
format: pbd_bt.class_map/1
classes:
  Bottle: [bottle, bottel, water bottle, oil bottle, milk bottle]   # COCO 39, KIT 6
  WineGlass: [wine glass, wineglass]                                 # COCO 40
  Glass: [drinking glass, glass cup, tumbler]
  Cup: [cup, tea cup, teacup, paper cup, red cup, green cup]         # COCO 41, KIT 7
  BlueCup: [blue cup, cup blue, blue_cup]
  YellowCup: [yellow cup, cup yellow]
  Mug: [mug, coffee mug, coffee cup, tea mug]
  Bowl: [bowl, mixing bowl, salad bowl, cereal bowl]                 # COCO 45, KIT 0
  Pot: [pot, cooking pot, saucepan, pan, stock pot]
  Vase: [vase, flower vase]                                          # COCO 75
  Plant: [potted plant, pottedplant, plant, flower pot, houseplant]  # COCO 58
  WateringCan: [watering can, watering_can, wateringcan, watering pot]
  Can: [can, tin can, soda can, drink can, tin]
  SaltShaker: [salt shaker, salt, pepper shaker, shaker, salt cellar]
  Box: [box, small box, carton, cardboard box]
  Cereals: [cereals, cereal, cereal box, cereals box]                # KIT 9
  Spaghetti: [spaghetti, spaghetti box, pasta, pasta box, noodles]
  Bag: [bag, snack bag, chips bag, crisps bag]
  Spoon: [spoon, tablespoon, teaspoon, ladle]                        # COCO 44
  Whisk: [whisk]                                                     # KIT 4
  Knife: [knife, kitchen knife]                                      # COCO 43, KIT 1
  Hammer: [hammer]                                                   # KIT 5
  Saw: [saw]                                                         # KIT 12
  Screwdriver: [screwdriver, screw driver]                           # KIT 2
  Sponge: [sponge]                                                   # KIT 10
  Cloth: [cloth, towel, rag, napkin, dish towel]
  Table: [dining table, table, desk, kitchen table]                  # COCO 60
  Tray: [tray, serving tray]
  Plate: [plate, dish, dinner plate]
  CuttingBoard: [cutting board, cuttingboard, chopping board]        # KIT 3
  Coaster: [coaster]
  Banana: [banana, bananas]                                          # COCO 46, KIT 8
  Apple: [apple, apples]                                             # COCO 47
  Orange: [orange, oranges, tangerine, mandarin]                     # COCO 49
  Broccoli: [broccoli]                                               # COCO 50
  Carrot: [carrot, carrots]                                          # COCO 51
  Sandwich: [sandwich]                                               # COCO 48
  HotDog: [hot dog, hotdog]                                          # COCO 52
  Pizza: [pizza]                                                     # COCO 53
  Donut: [donut, doughnut]                                           # COCO 54
  Cake: [cake]                                                       # COCO 55
  Fork: [fork]                                                       # COCO 42
  Scissors: [scissors]                                               # COCO 76
  CellPhone: [cell phone, cellphone, phone, smartphone, mobile phone] # COCO 67
  RemoteControl: [remote, remote control]                            # COCO 65
  ComputerMouse: [mouse, computer mouse]                             # COCO 64
  Book: [book]                                                       # COCO 73
  Toothbrush: [toothbrush, tooth brush]                              # COCO 79
  TeddyBear: [teddy bear, teddy, soft toy, stuffed animal]           # COCO 77
  Ball: [sports ball, ball, tennis ball]                             # COCO 32
  Wood: [wood, wooden block, wooden wedge, wood block]               # KIT 11
  HardDrive: [hard drive, harddrive, hdd]                            # KIT 13
