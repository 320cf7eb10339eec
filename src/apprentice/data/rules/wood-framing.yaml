# Fastening rules for light wood framing, used by `apprentice bim frame`.
# Copy this file, edit it and pass it with `--rules FILE` to change the schedule.
# Lengths below are in `length_unit` (the codes give them in inches);
# `approach`, `stacks` and `cell` distances are in metres.
name: wood-framing-irc2018
length_unit: in
tolerance: 0.01            # contact / alignment tolerance between members
min_overlap: 0.5           # members closer than this across a joint do not touch
edge_distance: 0.375       # panel fasteners at least 3/8 in from panel edges and member ends

# Sheathing and board fasteners, first matching rule wins. `match` words are
# looked for (case-insensitively) in the panel's material name and category,
# its type's name and its name / ObjectType.
panels:
  - name: gypsum-board-walls
    source: >-
      IRC 2018 R702.3.5 and Table R702.3.5 (1/2 in and 5/8 in gypsum board,
      regular or Type X, applied to walls, framing at most 24 in o.c.): screws
      (Type W or S, penetrating wood framing at least 5/8 in) at most 16 in o.c.
      along every framing member behind the board
    match: [gypsum, drywall, plasterboard, type x, gipskarton, gipsplatte, gipsfaser,
            plâtre, platre, placo, ba13]
    method: screwing
    prefix: screw
    fastener: Type W drywall screw 1-1/4 in
    length: 1.25
    diameter: 0.138        # #6 screw
    min_penetration: 0.625 # R702.3.5.1: screws penetrate wood framing at least 5/8 in
    spacing_edge: 16
    spacing_field: 16
    edge_zone: 2.0         # a member line this close to a board edge is an edge line
  - name: wood-structural-panel-sheathing
    source: >-
      IRC 2018 Table R602.3(1), wood structural panels (wall sheathing) to
      framing: 8d common nails (2-1/2 in x 0.131 in) at 6 in o.c. on panel edges
      and 12 in o.c. at intermediate supports (field)
    match: [osb, plywood, oriented strand, wood structural, sheathing, wsp, sperrholz,
            holzwerkstoff, beplankung, contreplaqué, contreplaque, panneau de bois]
    method: nailing
    prefix: nail
    fastener: 8d common nail 2-1/2 in x 0.131 in
    length: 2.5
    diameter: 0.131
    spacing_edge: 6
    spacing_field: 12
    edge_zone: 2.0
default_panel_rule: null   # name of a rule for panels no rule matches (null: error)

# Member-to-member joints. Every nail gives its length and diameter (inches); the
# penetration into the member the tip ends in is checked against `penetration`.
penetration:
  min_diameters: 6
  source: >-
    AWC NDS 2018, chapter 12 (dowel-type fasteners), nails: the penetration into
    the main member is at least 6 diameters (10 D for full design values); a joint
    whose nail cannot reach that is reported by member, not generated
joints:
  stud_plate:
    source: >-
      IRC 2018 Table R602.3(1), row 'Top or bottom plate to stud': 2-16d common
      (3-1/2 in x 0.162 in) end nails, or 4-8d common (2-1/2 in x 0.131 in) toe nails
    method: nailing
    prefix: nail
    end_nail: {count: 2, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
               diameter: 0.162}
    # Toe nails replace end nails where the end-nail face cannot be reached in
    # place (the bottom of a bottom plate stands on the floor) or lies on an
    # opening's edge (under a header, on top of a sill).
    toe_nail: {count: 4, fastener: 8d common nail 2-1/2 in x 0.131 in, length: 2.5,
               diameter: 0.131, angle: 30, start: 1.0}   # degrees from the stud axis
  header_stud:
    source: >-
      IRC 2018 Table R602.3(1), row 'Continuous header to stud': 4-8d common
      (2-1/2 in x 0.131 in) toe nails (a header too deep for end nails into the
      jack / cripple under or over it)
    method: nailing
    prefix: nail
    end_nail: {count: 4, fastener: 8d common nail 2-1/2 in x 0.131 in, length: 2.5,
               diameter: 0.131}
    toe_nail: {count: 4, fastener: 8d common nail 2-1/2 in x 0.131 in, length: 2.5,
               diameter: 0.131, angle: 30, start: 1.0}
  track_end:
    source: >-
      header, sill and blocking ends butting a stud: 2-16d common end nails through
      the stud (by analogy with row 'Top or bottom plate to stud')
    method: nailing
    prefix: nail
    end_nail: {count: 2, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
               diameter: 0.162}
  plate_plate:
    source: >-
      IRC 2018 Table R602.3(1), row 'Top plate to top plate': 16d common
      (3-1/2 in x 0.162 in) at 16 in o.c., face nail
    method: nailing
    prefix: nail
    face_nail: {count: 1, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
                diameter: 0.162, spacing: 16}
  top_plate_splice:
    source: >-
      IRC 2018 Table R602.3(1), row 'Double top plate splice' (SDC A-D2, braced wall
      line spacing < 25 ft): 8-16d common face nails in the lapped area; R602.3.2:
      end joints of the two plates offset at least 24 in
    method: nailing
    prefix: nail
    face_nail: {count: 8, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
                diameter: 0.162}
    lap: 24                # the lapped area: 24 in each side of a joint in either plate
    min_offset: 24
  stud_stud:
    source: >-
      IRC 2018 Table R602.3(1), row 'Stud to stud (not at braced wall panels)':
      16d common (3-1/2 in x 0.162 in) at 24 in o.c., face nail (king to jack studs)
    method: nailing
    prefix: nail
    face_nail: {count: 1, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
                diameter: 0.162, spacing: 24}
  built_up_header:
    source: >-
      IRC 2018 Table R602.3(1), row 'Built-up header (2 in to 2 in header)': 16d
      common (3-1/2 in x 0.162 in) at 16 in o.c. along each edge, face nail
    method: nailing
    prefix: nail
    face_nail: {count: 1, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,
                diameter: 0.162, spacing: 16}

# How pieces are brought into place (metres). Directions are motions in the
# wall frame (x along the wall, y through it, z up); the first whose approach
# poses stay inside the wall's bounding box and whose swept box hits nothing
# already placed is used.
approach:
  clearances: [0.15, 0.02]
  directions: [[0, 0, -1], [-1, 0, 0], [1, 0, 0]]

# Material stacks (metres): one stack per type, one material per target.
stacks:
  distance: 1.5            # from the wall's front face to the staging area
  gap: 0.3                 # between stacks
  stand_height: 0.5        # top of the stands the stacks lie on
  row_length: 4.0          # staging rows at most this long (or the wall's length)
  max_height: 1.5          # a stack taller than this (stand included) becomes two

# What the handling arm lifts: piece mass = volume x density (kg/m3, first word in the
# piece's material / type words that matches), plus the gripper, against the arm's
# catalogue payload.
payload:
  densities: {gypsum: 700, drywall: 700, osb: 650, plywood: 600, lvl: 600, wood: 500,
              lumber: 500, pine: 550, spf: 450}
  default_density: 550
  gripper_mass: 25          # vacuum gripper (kg)

# The default cell (metres): two arms and a CNC saw like the case studies. The arms
# are the catalogue model named here (reach and payload from the catalogue), on
# pedestals `base_height` high, each on a linear track `track_length` long running
# along the wall (0: fixed). Every pose must lie within the arm's catalogue reach of
# its track; a job that does not fit the cell is refused, never given a bigger arm.
cell:
  arm_model: KR 120 R2700
  base_height: 1.0
  track_length: 12.0
  handling_offset: 0.75    # handling arm base in front of the wall's front face
  tool_offset: 0.75        # tool arm base behind the wall's back face
  margin: 0.25
  obstacle_distance: 3.0   # existing structure this close to the job becomes obstacles
