data_root: ${oc.env:VISTA_DATA,data}   # root of the episode stores (env VISTA_DATA overrides)
artifacts: ${oc.env:VISTA_ARTIFACTS,artifacts}   # root of the stage artifact store (env VISTA_ARTIFACTS overrides)
