# Mobility Controllers: a folder of clips analysed on a render farm (Open Job Description).
# The same three steps as `scripts/mobility_cli.py batch`: Manifest lists the clips into
# OutputFolder/manifest.json, Clips analyses them (one task per chunk of clip numbers, each task
# one Blender process reused for its chunk's clips), Merge writes library.json and report.html.
#   openjd check farm/mobility_batch.yaml
#   openjd run farm/mobility_batch.yaml -p ClipFolder=clips -p OutputFolder=out -p MobilityRoot=.
specificationVersion: jobtemplate-2023-09
extensions:
- TASK_CHUNKING
name: Mobility batch
description: Mobility controllers, maps, library and report for every clip of a folder.
parameterDefinitions:
- name: ClipFolder
  type: PATH
  objectType: DIRECTORY
  dataFlow: IN
  description: The clips (.bvh, .fbx, .glb/.gltf, .blend), searched recursively.
- name: OutputFolder
  type: PATH
  objectType: DIRECTORY
  dataFlow: OUT
  description: The results; a rerun into the same folder skips the clips already done.
- name: MobilityRoot
  type: PATH
  objectType: DIRECTORY
  dataFlow: IN
  description: A checkout of the Mobility Controllers repository (its scripts/batch.py).
- name: Python
  type: STRING
  default: python
  description: A Python with the bpy module (pip install bpy), on the worker hosts.
- name: Maps
  type: STRING
  default: planar
  description: Maps per clip, comma separated (planar, orientation, volume), empty for none.
- name: Cell
  type: FLOAT
  default: 0
  minValue: 0
  description: Map cell in metres (0 = from each clip).
- name: SaveBlends
  type: STRING
  default: "no"
  allowedValues: ["no", "yes"]
  description: Save each analysed clip's .blend with its maps.
- name: MaxClips
  type: INT
  default: 100
  minValue: 1
  description: Clip numbers the Clips step covers; the Manifest step fails if the folder holds more.
- name: ChunkSize
  type: INT
  default: 10
  minValue: 1
  description: Clips per task (one Blender start-up per task).
steps:
- name: Manifest
  script:
    actions:
      onRun:
        command: "{{Param.Python}}"
        args:
        - "{{Param.MobilityRoot}}/scripts/batch.py"
        - manifest
        - "{{Param.ClipFolder}}"
        - --out
        - "{{Param.OutputFolder}}"
        - --maps={{Param.Maps}}
        - --cell={{Param.Cell}}
        - --save-blends={{Param.SaveBlends}}
        - --max-clips={{Param.MaxClips}}
- name: Clips
  dependencies:
  - dependsOn: Manifest
  parameterSpace:
    taskParameterDefinitions:
    - name: ClipNumber
      type: CHUNK[INT]
      range: "1-{{Param.MaxClips}}"
      chunks:
        defaultTaskCount: "{{Param.ChunkSize}}"
        rangeConstraint: CONTIGUOUS
  script:
    actions:
      onRun:
        command: "{{Param.Python}}"
        args:
        - "{{Param.MobilityRoot}}/scripts/batch.py"
        - clips
        - --out
        - "{{Param.OutputFolder}}"
        - --indices={{Task.Param.ClipNumber}}
        - --jobs=1
- name: Merge
  dependencies:
  - dependsOn: Clips
  script:
    actions:
      onRun:
        command: "{{Param.Python}}"
        args:
        - "{{Param.MobilityRoot}}/scripts/batch.py"
        - merge
        - --out
        - "{{Param.OutputFolder}}"
