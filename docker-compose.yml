# The paper's mission across containers: every process a client of the Zenoh router.
# The commands are those of mission.launcher.mission_commands(topology="router", host="zenoh"),
# which `formation up --topology router` runs locally (tests/test_docker.py checks both agree).
x-role: &role
  image: quad-formation:0.1.0
  build: .
  depends_on: [zenoh]
  volumes:
    - ./scenarios:/scenarios:ro
    - runs:/runs

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    ports: ["7447:7447"]
    command: ["--cfg", "scouting/multicast/enabled:false"]

  plant:
    <<: *role
    command: ["python", "-m", "plant.run", "--scenario", "/scenarios/paper.toml", "--mode", "client", "--connect", "tcp/zenoh:7447", "--run", "mission"]

  logger:
    <<: *role
    command: ["python", "-m", "plant.logger", "--mode", "client", "--connect", "tcp/zenoh:7447", "--run", "mission", "--out", "/runs"]

  leader:
    <<: *role
    command: ["python", "-m", "agents.run", "--id", "leader", "--mode", "client", "--connect", "tcp/zenoh:7447", "--run", "mission"]

  f1:
    <<: *role
    command: ["python", "-m", "agents.run", "--id", "f1", "--mode", "client", "--connect", "tcp/zenoh:7447", "--run", "mission"]

  f2:
    <<: *role
    command: ["python", "-m", "agents.run", "--id", "f2", "--mode", "client", "--connect", "tcp/zenoh:7447", "--run", "mission"]

volumes:
  runs:
