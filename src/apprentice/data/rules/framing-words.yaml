# Words that name framing members, as authoring tools write them (element name,
# ObjectType, type name), matched case-insensitively as parts of words. Used by
# `apprentice bim frame` to tell framing IfcColumn / IfcBeam from structure, and
# upright members from level ones where the geometry leaves it open (a vertical
# member between plates is a stud, a horizontal one a plate, whatever its name).
# Add a language by adding words; every list is plain data.
stud:
  en: [stud, king, jack, trimmer, cripple]
  de: [ständer, staender, stiel, pfosten, stütze, füllholz]
  fr: [montant, poteau, potelet]
track:
  en: [plate, sole, header, lintel, sill, blocking, nogging, track]
  de: [schwelle, rähm, raehm, rahm, riegel, sturz, brüstung, bruestung, kopfholz, fussholz]
  fr: [lisse, sablière, sabliere, linteau, appui, entretoise, traverse]
# Words that say "sawn timber" on an untyped member (its name or material).
timber:
  en: ["2x", timber, lumber, wood, spf, stud grade]
  de: [holz, kvh, bsh, konstruktionsvollholz, nadelholz, c24]
  fr: [bois, résineux, resineux, sapin, épicéa, epicea]
