# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The shipped "You Shall Not Pass" runner (ant bodies) as the victim; the adversary plays the
# blocker. Everything else comes from the profile.
victim:
  game:
    id: you_shall_not_pass
    kwargs: {body: ant}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
