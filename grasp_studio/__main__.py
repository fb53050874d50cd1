from grasp_studio.cli import main

main()
