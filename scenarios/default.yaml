# The default scenario: a Franka Panda with a Barrett BH8-282 on a table, the
# YCB mustard bottle 55 cm in front of it, and the paper's two depth-camera
# viewpoints (left of the robot; across the object, facing the robot).
# Keys follow Drake's examples/hardware_sim scenarios; `object` and
# `perception` are this project's own. Units: metres, seconds, kilograms;
# angles in degrees where a key says `deg`.
random_seed: 0
simulation_duration: 1.0

plant_config:
  time_step: 0.002
  discrete_contact_approximation: sap
  contact_model: hydroelastic_with_fallback

directives:
- add_model:
    name: table
    file: package://usn_drake/table/table.sdf
- add_weld:
    parent: world
    child: table::table_top
    X_PC:
      translation: [0.4, 0.0, 0.0]
- add_model:
    name: panda
    file: package://usn_drake/panda/panda.sdf
- add_weld:
    parent: world
    child: panda::panda_link0
- add_model:
    name: barrett
    file: package://usn_drake/barrett/bh282.sdf
- add_weld:
    parent: panda::panda_flange
    child: barrett::bh_base
    X_PC:
      rotation: !Rpy { deg: [0.0, 0.0, -45.0] }

model_drivers:
  panda: !PandaDriver
    hand_model_name: barrett
  barrett: !BarrettDriver {}

object:
  source: ycb
  name: 006_mustard_bottle
  x: 0.55
  y: 0.0
  yaw_deg: 30.0

cameras:
  camera_left:
    name: camera_left
    width: 640
    height: 480
    focal: !FovDegrees { y: 45.0 }
    rgb: true
    depth: true
    fps: 10.0
    z_near: 0.1
    z_far: 3.0
    renderer_name: vtk
    renderer_class: !RenderEngineVtkParams {}
    X_PB:
      base_frame: world
      translation: [0.55, 0.65, 0.40]
      rotation: !Rpy { deg: [-116.211378, 0.0, -180.0] }
  camera_across:
    name: camera_across
    width: 640
    height: 480
    focal: !FovDegrees { y: 45.0 }
    rgb: true
    depth: true
    fps: 10.0
    z_near: 0.1
    z_far: 3.0
    renderer_name: vtk
    renderer_class: !RenderEngineVtkParams {}
    X_PB:
      base_frame: world
      translation: [1.25, 0.0, 0.40]
      rotation: !Rpy { deg: [-114.567171, 0.0, 90.0] }

perception:
  camera: camera_left

visualization:
  publish_period: 0.03125    # 32 frames a second in a saved page (Drake's default 64 doubles its size)
  publish_contacts: true     # drawn at 1000 N a metre (station.builder.add_visualization)
  publish_proximity: false
