from corneal_cut_sim.cli import main

raise SystemExit(main())
