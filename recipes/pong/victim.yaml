# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The built-in default audit: the shipped pong victim, with every other setting taken from the
# quick profile (robustrl audit recipes/pong/victim.yaml --profile paper for the paper's budgets).
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
