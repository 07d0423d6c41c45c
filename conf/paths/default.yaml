data_root: ${oc.env:VISTA_DATA,data}   # root of the episode stores (env VISTA_DATA overrides)
